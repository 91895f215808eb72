"""The wheel ships envs/ (cycles, maps, vehicle) and conf/; a non-editable install works from elsewhere."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(out)], check=True, capture_output=True, timeout=600)
    return next(out.glob("phev_marl-*.whl"))


def test_wheel_contains_data_and_configs(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for cycle in ("udds", "wltc_class3b", "us06", "hwfet", "nedc", "artemis_urban", "artemis_rural"):
        assert f"phev_marl/envdata/cycles/{cycle}.csv" in names
    assert "phev_marl/envdata/vehicles/immd_phev.toml" in names
    assert "phev_marl/envdata/README.md" in names
    assert any(n.startswith("phev_marl/envdata/licenses/") for n in names)
    assert "phev_marl/hydra_conf/config.yaml" in names
    assert "phev_marl/py.typed" in names
    for init in sorted((REPO / "phev_marl").rglob("__init__.py")):  # every subpackage, e.g. phev_marl.evaluation
        assert init.relative_to(REPO).as_posix() in names, f"{init.parent.name} is missing from pyproject's packages"


def test_installed_wheel_loads_every_cycle_and_the_vehicle_outside_the_repo(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=600)
    code = (
        "import phev_marl, phev_marl.cycles as c, phev_marl.sim as s;"
        f"assert phev_marl.__file__.startswith({str(target)!r}), phev_marl.__file__;"
        "[c.load(n) for n in c.available()];"
        "v = s.load_vehicle(); assert 'envdata' in v.provenance['file'];"
        "print(s.simulate(s.ThermostatController(), 'udds', 0.3).summary['shortfall_steps'])"
    )
    # The kernel interpreted (NUMBA_DISABLE_JIT): the fresh install has no numba cache, and compiling it there
    # would take half a minute; the compiled kernel is what every other test runs.
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin", "NUMBA_DISABLE_JIT": "1"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "0"


def test_wheel_metadata_has_classifiers_and_project_urls(wheel):
    """The wheel's METADATA (what PyPI shows): classifiers and the Source / Documentation / Issues links."""
    from email.parser import Parser

    with zipfile.ZipFile(wheel) as z:
        name = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        meta = Parser().parsestr(z.read(name).decode())
    classifiers = meta.get_all("Classifier") or []
    assert "Programming Language :: Python :: 3.11" in classifiers and "Typing :: Typed" in classifiers
    urls = dict(u.split(", ", 1) for u in meta.get_all("Project-URL") or [])
    home = "https://github.com/phev-marl/phev-marl"
    assert urls["Source"] == home and urls["Issues"] == f"{home}/issues"
    assert urls["Documentation"].startswith(home) and urls["Changelog"].endswith("CHANGELOG.md")
