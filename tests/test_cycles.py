"""Tests for phev_marl.cycles: shipped data, user CSVs, errors, slicing and the learning cycle."""

from __future__ import annotations

import csv
import pickle
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from phev_marl import cycles
from phev_marl.cycles import LEARNING_PHASES, DriveCycle

SUMMARY = Path(__file__).resolve().parents[1] / "envs" / "cycles" / "cycles_summary.csv"


def _summary_rows() -> list[dict[str, str]]:
    with SUMMARY.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _write(tmp_path: Path, text: str, name: str = "my_cycle.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -- shipped cycles ------------------------------------------------------------------------------


def test_available_lists_the_shipped_cycles() -> None:
    assert cycles.available() == [
        "udds",
        "hwfet",
        "us06",
        "wltc",
        "nedc",
        "artemis_urban",
        "artemis_rural",
    ]


@pytest.mark.parametrize("row", _summary_rows(), ids=lambda r: r["cycle"])
def test_shipped_cycle_matches_published_figures(row: dict[str, str]) -> None:
    name = "wltc" if row["cycle"] == "wltc_class3b" else row["cycle"]
    c = cycles.load(name)
    assert c.name == name
    assert c.time_s.shape == (int(row["samples"]),)
    assert c.n_steps == int(row["samples"]) - 1
    assert c.duration_s == pytest.approx(float(row["duration_s"]))
    assert c.distance_km == pytest.approx(float(row["distance_km"]), abs=0.001)
    if name == "nedc":  # published as "11.0 km", 10.93-11.02 km depending on the source
        assert 10.93 <= c.distance_km <= 11.02
    else:
        assert c.distance_km == pytest.approx(float(row["ref_distance_km"]), abs=0.01)
    assert c.max_speed_kmh == pytest.approx(float(row["max_speed_kmh"]), abs=0.005)
    assert c.max_speed_kmh == pytest.approx(float(row["ref_max_speed_kmh"]), abs=0.05)
    assert c.mean_speed_kmh == pytest.approx(float(row["mean_speed_kmh"]), abs=0.005)
    assert c.accel_mps2.max() == pytest.approx(float(row["max_accel_mps2"]), abs=0.005)
    assert c.accel_mps2.min() == pytest.approx(float(row["max_decel_mps2"]), abs=0.005)
    assert c.time_s[0] == 0.0
    np.testing.assert_array_equal(np.diff(c.time_s), 1.0)


def test_ref_duration_matches_except_us06_driving_time() -> None:
    for row in _summary_rows():
        c = cycles.load(row["cycle"])
        if row["cycle"] == "us06":  # EPA quotes 596 s of driving; the schedule runs 0-600 s.
            assert c.duration_s == 600.0
        else:
            assert c.duration_s == pytest.approx(float(row["ref_duration_s"]))


@pytest.mark.parametrize("alias", ["wltc", "WLTC", "wltc_class3b", "wltp", " Wltp "])
def test_wltc_aliases_and_case(alias: str) -> None:
    assert cycles.load(alias) == cycles.load("wltc")
    assert cycles.load(alias).name == "wltc"


def test_names_are_case_insensitive() -> None:
    assert cycles.load("UDDS") == cycles.load("udds")
    assert cycles.load("Artemis_Rural").name == "artemis_rural"


def test_loading_a_drivecycle_returns_it() -> None:
    c = cycles.load("udds")
    assert cycles.load(c) is c


def test_unknown_name_lists_available() -> None:
    with pytest.raises(ValueError, match=r"Unknown drive cycle 'jc08'.*udds.*artemis_rural"):
        cycles.load("jc08")


def test_wrong_type_raises() -> None:
    with pytest.raises(ValueError, match="expects a cycle name"):
        cycles.load(42)  # type: ignore[arg-type]


# -- derived quantities and immutability ---------------------------------------------------------


def test_derived_quantities() -> None:
    c = DriveCycle("tri", np.arange(4.0), np.array([0.0, 2.0, 4.0, 0.0]))
    assert c.n_steps == 3
    np.testing.assert_array_equal(c.step_speed_mps, [1.0, 3.0, 2.0])
    np.testing.assert_array_equal(c.accel_mps2, [2.0, 2.0, -4.0])
    assert c.distance_km == pytest.approx(6.0 / 1000.0)
    assert c.duration_s == 3.0
    assert c.max_speed_kmh == pytest.approx(4.0 * 3.6)
    assert c.mean_speed_kmh == pytest.approx(2.0 * 3.6)


def test_arrays_are_read_only() -> None:
    c = cycles.load("udds")
    for arr in (c.time_s, c.speed_mps, c.step_speed_mps, c.accel_mps2):
        assert not arr.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0


def test_constructor_copies_input() -> None:
    v = np.array([0.0, 1.0, 0.0])
    c = DriveCycle("x", np.arange(3.0), v)
    v[1] = 99.0
    assert c.speed_mps[1] == 1.0


def test_frozen() -> None:
    c = cycles.load("udds")
    with pytest.raises(AttributeError):
        c.name = "other"  # type: ignore[misc]


def test_pickle_round_trip_keeps_read_only() -> None:
    c = cycles.load("us06")
    c2 = pickle.loads(pickle.dumps(c))
    assert c2 == c
    assert not c2.speed_mps.flags.writeable


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"time_s": np.zeros((2, 2)), "speed_mps": np.zeros((2, 2))}, r"time_s must be 1-D"),
        ({"time_s": np.arange(3.0), "speed_mps": np.zeros((3, 1))}, r"speed_mps must be 1-D"),
        ({"time_s": np.arange(3.0), "speed_mps": np.zeros(4)}, r"time_s and speed_mps .* length"),
        ({"time_s": np.arange(1.0), "speed_mps": np.zeros(1)}, r"time_s needs at least 2"),
        ({"time_s": np.array([0.0, np.nan]), "speed_mps": np.zeros(2)}, r"time_s\[1\].*finite"),
        ({"time_s": np.arange(2.0), "speed_mps": np.array([0, np.inf])}, r"speed_mps\[1\].*finite"),
        ({"time_s": np.arange(2.0), "speed_mps": np.array([0, -1.0])}, r"speed_mps\[1\].*negative"),
        ({"time_s": np.array([0.0, 2.0]), "speed_mps": np.zeros(2)}, r"time_s must advance"),
        ({"time_s": np.array([0.0, 0.5]), "speed_mps": np.zeros(2), "dt_s": 0.5}, r"dt_s must be"),
        ({"time_s": np.arange(2.0), "speed_mps": ["a", "b"]}, r"speed_mps must be .* numbers"),
    ],
)
def test_drivecycle_validation(kwargs: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        DriveCycle("bad", **kwargs)


def test_drivecycle_empty_name() -> None:
    with pytest.raises(ValueError, match="name"):
        DriveCycle("", np.arange(2.0), np.zeros(2))


# -- user CSVs -----------------------------------------------------------------------------------


def test_user_csv_kmh(tmp_path: Path) -> None:
    path = _write(tmp_path, "time_s,speed_kmh,note\n0,0,a\n1,18,b\n2,36,c\n3,18,d\n")
    c = cycles.load(path)
    assert c.name == "my_cycle"
    np.testing.assert_allclose(c.speed_mps, [0.0, 5.0, 10.0, 5.0])
    assert c.distance_km == pytest.approx(0.0175)
    assert cycles.load(str(path)) == c


def test_user_csv_mps_any_column_order(tmp_path: Path) -> None:
    path = _write(tmp_path, "grade,speed_mps,time_s\n0,0,0\n0,5.5,1\n0,0,2\n\n")
    c = cycles.load(path)
    np.testing.assert_allclose(c.speed_mps, [0.0, 5.5, 0.0])
    np.testing.assert_array_equal(c.time_s, [0.0, 1.0, 2.0])


def test_user_csv_prefers_mps_when_both(tmp_path: Path) -> None:
    path = _write(tmp_path, "time_s,speed_kmh,speed_mps\n0,0,0\n1,3.6,2\n")
    np.testing.assert_allclose(cycles.load(path).speed_mps, [0.0, 2.0])


def test_shipped_file_loads_by_path() -> None:
    path = SUMMARY.parent / "udds.csv"
    c = cycles.load(path)
    assert c.name == "udds"
    assert c == cycles.load("udds")


def _match(path: Path, line: int | None, text: str) -> str:
    loc = re.escape(str(path)) + (rf", line {line}" if line is not None else "")
    return loc + ".*" + text


@pytest.mark.parametrize(
    ("text", "line", "pattern"),
    [
        ("", None, "empty"),
        ("\n\n", None, "empty"),
        ("time_s,speed_kmh\n", 1, "no data rows"),
        ("time_s,speed_kmh\n0,0\n", 2, "only one data row"),
        ("t,speed_kmh\n0,0\n1,0\n", 1, r"no 'time_s' column; columns found: \['t', 'speed_kmh'\]"),
        ("time_s,v\n0,0\n1,0\n", 1, r"no speed column .*columns found: \['time_s', 'v'\]"),
        ("time_s,speed_kmh\n0,0\n1,abc\n", 3, r"speed_kmh = 'abc' is not a number"),
        ("time_s,speed_kmh\n0,0\n1,3.5\nx,2\n", 4, r"time_s = 'x' is not a number"),
        ("time_s,speed_kmh\n0,0\n1\n", 3, r"column 'speed_kmh' .* missing"),
        ("time_s,speed_kmh\n0,0\n1,nan\n", 3, r"not finite"),
        ("time_s,speed_kmh\n0,0\n1,0\ninf,0\n", 4, r"time_s = 'inf' is not finite"),
        ("time_s,speed_kmh\n0,0\n1,-2\n", 3, r"negative"),
        ("time_s,speed_kmh\n0,0\n1,0\n1,0\n", 4, r"does not increase"),
        ("time_s,speed_kmh\n0,0\n2,0\n1,0\n", 4, r"does not increase"),
    ],
)
def test_bad_csv_raises_with_file_and_line(
    tmp_path: Path, text: str, line: int | None, pattern: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=_match(path, line, pattern)):
        cycles.load(path)


def test_error_line_numbers_count_blank_lines(tmp_path: Path) -> None:
    path = _write(tmp_path, "\ntime_s,speed_kmh\n0,0\n\n1,bad\n")
    with pytest.raises(ValueError, match=_match(path, 5, "not a number")):
        cycles.load(path)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.csv"
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*not found.*udds"):
        cycles.load(path)
    with pytest.raises(ValueError, match="nope.csv.*not found"):
        cycles.load(str(path))


def test_constant_non_1s_step_resamples_with_warning(tmp_path: Path) -> None:
    path = _write(tmp_path, "time_s,speed_mps\n0,0\n2,4\n4,8\n6,0\n")
    pattern = re.escape(str(path)) + ".*constant step of 2 s.*resampled"
    with pytest.warns(UserWarning, match=pattern):
        c = cycles.load(path)
    np.testing.assert_array_equal(c.time_s, np.arange(7.0))
    np.testing.assert_allclose(c.speed_mps, [0, 2, 4, 6, 8, 4, 0])


def test_sub_second_step_resamples(tmp_path: Path) -> None:
    t = np.arange(0.0, 3.01, 0.5)
    rows = "\n".join(f"{ti:g},{ti * 3.6:g}" for ti in t)
    path = _write(tmp_path, "time_s,speed_kmh\n" + rows + "\n")
    with pytest.warns(UserWarning, match="0.5 s"):
        c = cycles.load(path)
    np.testing.assert_array_equal(c.time_s, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(c.speed_mps, [0.0, 1.0, 2.0, 3.0])


def test_irregular_steps_resample_with_warning(tmp_path: Path) -> None:
    path = _write(tmp_path, "time_s,speed_mps\n0,0\n1,1\n3,3\n3.5,3.5\n5.7,1\n")
    with pytest.warns(UserWarning, match="irregular steps"):
        c = cycles.load(path)
    np.testing.assert_array_equal(c.time_s, np.arange(6.0))  # up to the last whole second
    np.testing.assert_allclose(c.speed_mps[:4], [0, 1, 2, 3])
    assert np.all(np.diff(c.time_s) == 1.0)


def test_1s_steps_do_not_warn(tmp_path: Path) -> None:
    path = _write(tmp_path, "time_s,speed_kmh\n10,0\n11,5\n12,0\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = cycles.load(path)
    assert c.duration_s == 2.0


def test_too_short_to_resample(tmp_path: Path) -> None:
    path = _write(tmp_path, "time_s,speed_kmh\n0,0\n0.5,1\n")
    with pytest.raises(ValueError, match="too short to resample"):
        cycles.load(path)


# -- segment and concatenate ---------------------------------------------------------------------


def test_segment_rebases_time_and_names() -> None:
    udds = cycles.load("udds")
    seg = udds.segment(100, 400)
    assert seg.name == "udds[100:400]"
    assert seg.time_s[0] == 0.0 and seg.duration_s == 300.0
    np.testing.assert_array_equal(seg.speed_mps, udds.speed_mps[100:401])


def test_segment_too_small_raises() -> None:
    with pytest.raises(ValueError, match=r"udds\[5000:6000\].*fewer than 2 samples"):
        cycles.load("udds").segment(5000, 6000)


@pytest.mark.parametrize("split_s", [20, 163, 333, 766, 1100])
def test_segment_concatenate_round_trip(split_s: int) -> None:
    udds = cycles.load("udds")
    assert udds.speed_mps[split_s] == 0.0
    joined = cycles.concatenate([udds.segment(0, split_s), udds.segment(split_s, 1369)], "udds")
    assert joined == udds
    assert joined.distance_km == pytest.approx(udds.distance_km, abs=1e-12)


def test_concatenate_additivity() -> None:
    parts = [cycles.load(n) for n in ("udds", "hwfet", "nedc")]
    joined = cycles.concatenate(parts, "three")
    assert joined.n_steps == sum(p.n_steps for p in parts)
    assert joined.distance_km == pytest.approx(sum(p.distance_km for p in parts))


def test_concatenate_discontinuous_raises() -> None:
    udds = cycles.load("udds")
    with pytest.raises(ValueError, match=r"udds\[0:200\].*jump"):
        cycles.concatenate([udds.segment(0, 200), udds], "bad")


def test_concatenate_within_tolerance_and_empty() -> None:
    a = DriveCycle("a", np.arange(2.0), np.array([0.0, 5.0]))
    b = DriveCycle("b", np.arange(2.0), np.array([5.005, 0.0]))
    joined = cycles.concatenate([a, b], "ab")
    np.testing.assert_array_equal(joined.speed_mps, [0.0, 5.0, 0.0])
    with pytest.raises(ValueError, match="at least one"):
        cycles.concatenate([], "none")


# -- learning cycle ------------------------------------------------------------------------------


def test_learning_phases_start_and_end_at_standstill() -> None:
    assert list(LEARNING_PHASES) == ["low_speed", "max_acceleration", "medium_speed", "high_speed"]
    for cyc, start, end in LEARNING_PHASES.values():
        seg = cycles.load(cyc).segment(start, end)
        assert seg.speed_mps[0] == 0.0 and seg.speed_mps[-1] == 0.0
    assert LEARNING_PHASES["high_speed"] == ("wltc", 1023, 1477)  # GTR 15 phase "High"


def test_max_acceleration_phase_holds_us06_peak() -> None:
    us06 = cycles.load("us06")
    _, start, end = LEARNING_PHASES["max_acceleration"]
    assert cycles.load("us06").segment(start, end).accel_mps2.max() == us06.accel_mps2.max()


def test_learning_cycle_same_seed_identical() -> None:
    a = cycles.learning_cycle(np.random.default_rng(123))
    b = cycles.learning_cycle(np.random.default_rng(123))
    assert a == b


def test_learning_cycle_different_seeds_differ() -> None:
    names = {cycles.learning_cycle(np.random.default_rng(s)).name for s in range(20)}
    assert len(names) > 1


def test_learning_cycle_name_and_order() -> None:
    rng = np.random.default_rng(7)
    order = np.random.default_rng(7).permutation(4)
    c = cycles.learning_cycle(rng)
    assert c.name == f"learning[{','.join(map(str, order))}]"
    phases = [cycles.load(cy).segment(s, e) for cy, s, e in LEARNING_PHASES.values()]
    first = phases[order[0]]
    np.testing.assert_array_equal(c.speed_mps[: first.n_steps + 1], first.speed_mps)


def test_all_orders_same_distance_and_duration() -> None:
    fixed = cycles.learning_cycle_fixed()
    assert fixed.name == "learning[0,1,2,3]"
    phases = [cycles.load(cy).segment(s, e) for cy, s, e in LEARNING_PHASES.values()]
    assert fixed.duration_s == sum(p.duration_s for p in phases)
    assert fixed.distance_km == pytest.approx(sum(p.distance_km for p in phases), abs=1e-12)
    for seed in range(30):
        c = cycles.learning_cycle(np.random.default_rng(seed))
        assert c.duration_s == fixed.duration_s
        assert c.distance_km == pytest.approx(fixed.distance_km, abs=1e-9)
        assert c.speed_mps[0] == 0.0 and c.speed_mps[-1] == 0.0
        assert c.time_s[0] == 0.0


def test_learning_cycle_rejects_non_generator() -> None:
    with pytest.raises(TypeError, match="Generator"):
        cycles.learning_cycle(0)  # type: ignore[arg-type]


def test_load_resolves_the_learning_cycle_by_name():
    fixed = cycles.learning_cycle_fixed()
    assert cycles.load("learning") == fixed and cycles.load("Learning_Fixed") == fixed
