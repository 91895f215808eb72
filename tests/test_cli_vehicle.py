"""``vehicle=`` on ``phev-marl compare``, ``dp`` and ``evaluate``: a vehicle file outside the package, its
maps resolved as ``load_vehicle`` (and ``simulate``) resolves them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phev_marl import cycles
from phev_marl.control.cli import dp_main
from phev_marl.evaluation.cli import compare_main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def car_and_cycle(tmp_path):
    car = tmp_path / "my_car.toml"
    text = (ROOT / "envs" / "vehicles" / "immd_phev.toml").read_text()
    assert "mass_kg = 1644.3" in text
    car.write_text(text.replace("mass_kg = 1644.3", "mass_kg = 1944.3", 1))  # a heavier car, the same maps
    short = cycles.load("udds").segment(0, 120)
    csv = tmp_path / "udds_120s.csv"
    np.savetxt(csv, np.column_stack([short.time_s, short.speed_mps]), delimiter=",", header="time_s,speed_mps",
               comments="")
    return car, csv


def test_compare_and_dp_drive_a_vehicle_file(car_and_cycle, tmp_path, capsys) -> None:
    car, csv = car_and_cycle
    base, heavy = tmp_path / "base", tmp_path / "heavy"
    assert compare_main(["methods=rule,aecms", f"cycles={csv}", "initial_socs=0.3", f"out={base}", "plots=false",
                         "verbose=false"]) == 0
    assert compare_main(["methods=rule,aecms", f"cycles={csv}", "initial_socs=0.3", f"out={heavy}", "plots=false",
                         "verbose=false", f"vehicle={car}"]) == 0
    assert (base / "compare.csv").read_text() != (heavy / "compare.csv").read_text()  # the file's car drove
    assert dp_main([f"cycle={csv}", "initial_soc=0.3", f"vehicle={car}", f"out={tmp_path / 'dp'}"]) == 0
    assert (tmp_path / "dp" / "dp.json").is_file()


def test_an_unknown_vehicle_is_refused_before_any_work(tmp_path, capsys) -> None:
    out = tmp_path / "dp"
    assert dp_main(["cycle=udds", "initial_soc=0.3", "vehicle=no_such_car", f"out={out}"]) == 2
    assert "unknown vehicle 'no_such_car'" in capsys.readouterr().err and not out.exists()
    assert compare_main(["methods=rule", "cycles=udds", f"out={tmp_path / 'c'}", "vehicle=no_such_car"]) == 2
    assert not (tmp_path / "c").exists()
