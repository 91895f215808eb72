"""The one number validator (phev_marl/_validate.py) and the one atomic writer (phev_marl/_io.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from phev_marl._io import atomic_write_bytes, make_out_dir, write_text_if_changed
from phev_marl._validate import choice, integer, number


class _MyError(ValueError):
    pass


@pytest.mark.parametrize(("value", "kw", "message"), [
    ("big", {}, "x must be a number, got 'big' (str)."),
    (True, {}, "x must be a number, got True (bool)."),
    (None, {}, "x must be a number, got None (NoneType)."),
    (math.nan, {}, "x must be finite, got nan."),
    (math.inf, {"low": 0}, "x must be finite, got inf."),
    (0.0, {"low": 0.0, "low_open": True}, "x must be > 0.0, got 0.0."),
    (-1, {"low": 0}, "x must be >= 0, got -1.0."),
    (1.0, {"high": 1, "high_open": True}, "x must be < 1, got 1.0."),
    (2.0, {"low": 0, "high": 1, "hint": "e.g. x=0.5"}, "x must be <= 1, got 2.0; e.g. x=0.5."),
])
def test_number_rejects_with_one_message_format(value, kw, message) -> None:
    with pytest.raises(ValueError) as info:
        number("x", value, **kw)
    assert str(info.value) == message


def test_number_accepts_and_converts() -> None:
    assert number("x", np.float32(0.5), low=0, high=1) == 0.5
    assert number("x", 3, low=3) == 3.0 and isinstance(number("x", np.int64(3)), float)
    assert number("x", 1.0, low=0, high=1) == 1.0  # closed bounds include the bound


def test_integer_and_choice() -> None:
    assert integer("n", np.int64(4), low=2) == 4
    with pytest.raises(ValueError, match=r"^n must be an integer >= 2, got 1\.$"):
        integer("n", 1, low=2)
    with pytest.raises(ValueError, match=r"^n must be an integer in \[1, 3\], got 2\.5 \(float\)\.$"):
        integer("n", 2.5, low=1, high=3)
    with pytest.raises(_MyError, match=r"mode must be one of \['a', 'b'\], got 'c'; e.g. mode=a"):
        choice("mode", "c", ("a", "b"), error=_MyError)


def test_error_class_is_the_callers() -> None:
    with pytest.raises(_MyError):
        number("x", "y", error=_MyError)


def test_atomic_writer_and_out_dir(tmp_path) -> None:
    p = tmp_path / "a.bin"
    atomic_write_bytes(p, b"one")
    assert p.read_bytes() == b"one" and not (tmp_path / "a.bin.tmp").exists()
    assert write_text_if_changed(tmp_path / "sub" / "t.txt", "x") is True
    assert write_text_if_changed(tmp_path / "sub" / "t.txt", "x") is False
    assert make_out_dir(tmp_path / "new" / "dir").is_dir()
    with pytest.raises(ValueError, match="is a file, not a folder"):
        make_out_dir(p)
