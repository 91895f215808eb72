"""Where the shipped data (the repository's ``envs/`` folder) lives, installed or in a checkout."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def data_root() -> Path:
    """The folder holding ``cycles/``, ``components/`` and ``vehicles/``.

    In a wheel, ``envs/`` is installed as the package ``phev_marl.envdata``; in a source checkout that
    is not installed, it is ``<repo>/envs``.
    """
    try:
        from importlib.resources import files

        root = Path(str(files("phev_marl.envdata")))
        if (root / "vehicles").is_dir():
            return root
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parents[1] / "envs"
