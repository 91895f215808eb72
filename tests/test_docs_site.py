"""The docs site builds with ``mkdocs build --strict``: every link, anchor and API reference resolves."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSING = [m for m in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")
           if importlib.util.find_spec(m.split(".")[0]) is None
           or (m == "mkdocstrings_handlers.python" and importlib.util.find_spec(m) is None)]


@pytest.mark.skipif(bool(MISSING), reason=f"the docs site needs {', '.join(MISSING)}: pip install -e '.[dev]'")
def test_site_builds_strict(tmp_path):
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                        "-d", str(site)], cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    # the API reference is generated from the docstrings, one page per package
    for package, name in [("sim", "simulate"), ("envs", "BatchedCore"), ("control", "solve_dp"),
                          ("train", "selection_key"), ("evaluation", "compare"), ("analysis", "mean_ci")]:
        page = (site / "reference" / package / "index.html").read_text()
        assert f"phev_marl.{package}" in page and name in page, f"reference/{package} does not document {name}"
    assert (site / "results" / "index.html").is_file()


def test_every_doc_page_is_in_the_nav():
    yml = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")
                   if not p.relative_to(ROOT / "docs").as_posix().startswith(("figures/", "tools/")))
    missing = [p for p in pages if f": {p}" not in yml]
    assert not missing, f"docs pages missing from mkdocs.yml's nav: {missing}"
