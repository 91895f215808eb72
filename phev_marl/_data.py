"""Where the shipped data (the repository's ``envs/`` folder) lives, installed or in a checkout."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def data_root() -> Path:
    """The folder holding ``cycles/``, ``components/`` and ``vehicles/``.

    In a wheel, ``envs/`` is installed as the package ``phev_marl.envdata``; in a source checkout that
    is not installed, it is ``<repo>/envs``. A checkout's own ``envs/`` comes first, so that a checkout
    run with ``PYTHONPATH`` beside an editable install of another checkout reads its own data.
    """
    local = Path(__file__).resolve().parents[1] / "envs"
    if (local / "vehicles").is_dir() and (local.parent / "pyproject.toml").is_file():
        return local
    try:
        from importlib.resources import files

        root = Path(str(files("phev_marl.envdata")))
        if (root / "vehicles").is_dir():
            return root
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parents[1] / "envs"
