"""The kernel's compile-time indices are written out in kernel.py, generated from the name tuples."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from phev_marl.sim import kernel

ROOT = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location("gen_kernel_fields", ROOT / "tools" / "gen_kernel_fields.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_block_is_up_to_date() -> None:
    gen = _generator()
    source = (ROOT / "phev_marl" / "sim" / "kernel.py").read_text()
    assert gen.render(source) == source, "run python tools/gen_kernel_fields.py"
    assert "globals()" not in source, "every index is written out, none is made through globals()"


def test_written_out_indices_match_the_tuples() -> None:
    for prefix, names, step, base in (("F_", kernel.FIELDS, 1, 0), ("S_", kernel.SCALARS, 1, 0),
                                      ("C_", kernel.CURVES, 3, 0), ("M_", kernel.MAPS, 5, 3 * len(kernel.CURVES))):
        expected = {prefix + n.upper(): base + step * k for k, n in enumerate(names)}
        have = {k: v for k, v in vars(kernel).items() if k.startswith(prefix) and k.isupper()}
        assert have == expected, prefix


def test_a_stale_block_is_detected() -> None:
    gen = _generator()
    source = (ROOT / "phev_marl" / "sim" / "kernel.py").read_text()
    stale = source.replace('    "soc",                    # SoC after the step\n', "", 1)
    assert stale != source and gen.render(stale) != stale
