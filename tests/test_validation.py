"""The model against the reference car's published test results (docs/model.md, "Validation against the
published results"): a change of physics that moves a figure out of its documented band fails here.

Published: US EPA 2022 Test Car List, 2022 Honda Accord Hybrid, test vehicle DJC21C configuration 1
(3625 lb ETW, the road load of the reference car), Tier 2 certification gasoline; mpg -> L/100 km as
235.215 / mpg. The model: charge-sustaining from SoC 0.28, SoC-corrected, with the starts' fuel; the
FTP-75 with a cold start at 25 deg C and the EPA's 43/57 city weighting (phev_marl.sim.ftp).
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import pytest

from phev_marl.control import RuleBasedController
from phev_marl.control.ecms import AdaptiveECMSController
from phev_marl.sim import Simulator, simulate
from phev_marl.sim.ftp import simulate_ftp75

SIM = Simulator()
MPG_TO_L_PER_100KM = 235.215

# test -> published mpg (the Test Car List's RND_ADJ_FE of the test)
PUBLISHED_MPG = {"ftp75_city": 70.9, "hwfet": 70.5, "us06": 47.0}

# (test, method) -> the model's difference to the published figure, %, as documented in docs/model.md.
DOCUMENTED_DIFFERENCE_PCT = {
    ("ftp75_city", "rule"): -2.8, ("ftp75_city", "aecms"): -6.9,
    ("hwfet", "rule"): 7.7, ("hwfet", "aecms"): 3.9,
    ("us06", "rule"): -4.7, ("us06", "aecms"): -7.5,
}
TOLERANCE_PCT_POINTS = 1.5
"""How far a difference may move from its documented value before the docs (and the validation table)
must be redone: a change of physics moves at least one of them by more (the cold start alone moves the
FTP-75 figures by 7.5-10 points; 250 W more auxiliary load moves them by 7, a 4 % change of the engine
map the highway figures by 4)."""
BAR_PCT = 10.0
"""The validation bar: rule-based and adaptive ECMS within 10 % of the car's FTP-75 city (cold start) and
HWFET figures (docs/model.md, "Validation against the published results")."""
BAR_TESTS = ("ftp75_city", "hwfet")

CONTROLLERS = {"rule": RuleBasedController, "aecms": AdaptiveECMSController}
MODEL_MD = Path(__file__).resolve().parents[1] / "docs" / "model.md"
TABLE_ROWS = {"ftp75_city": "| FTP-75, city weighting", "hwfet": "| HWFET (HWFE", "us06": "| US06 ("}
AUX_RANGE_W = (500.0, 1050.0)
"""The auxiliary load's plausible range (docs/model.md, "Low-load figures"): FASTSim's two 2016 Prius files."""


@functools.lru_cache(maxsize=None)      # the band and the bar tests read the same drives
def _model_l_per_100km(test: str, method: str) -> float:
    if test == "ftp75_city":
        return simulate_ftp75(CONTROLLERS[method], 0.28, simulator=SIM).summary["fuel_city_l_per_100km"]
    return simulate(CONTROLLERS[method](), test, 0.28, simulator=SIM,
                    record="summary").summary["fuel_total_corrected_l_per_100km"]


@pytest.mark.parametrize(("test", "method"), sorted(DOCUMENTED_DIFFERENCE_PCT))
def test_model_stays_within_its_documented_band_of_the_published_result(test, method):
    published = MPG_TO_L_PER_100KM / PUBLISHED_MPG[test]
    diff = (_model_l_per_100km(test, method) / published - 1.0) * 100.0
    assert diff == pytest.approx(DOCUMENTED_DIFFERENCE_PCT[test, method], abs=TOLERANCE_PCT_POINTS), (
        f"{method} on {test}: {diff:+.1f} % against the published {published:.3f} L/100 km, documented "
        f"{DOCUMENTED_DIFFERENCE_PCT[test, method]:+.1f} %: redo docs/model.md, 'Validation against the "
        "published results', and this table")


@pytest.mark.parametrize("method", sorted(CONTROLLERS))
@pytest.mark.parametrize("test", BAR_TESTS)
def test_validation_bar_is_met(test, method):
    """The FTP-75 with a cold start within 10 % of the published city figure, HWFET within 10 % of the
    highway figure, for rule-based and adaptive ECMS."""
    published = MPG_TO_L_PER_100KM / PUBLISHED_MPG[test]
    diff = (_model_l_per_100km(test, method) / published - 1.0) * 100.0
    assert abs(diff) < BAR_PCT, f"{method} on {test}: {diff:+.1f} % against the published {published:.3f} L/100 km"


def test_documented_table_is_the_one_this_file_holds():
    """docs/model.md's validation table states the differences this file checks (rule-based, adaptive ECMS)."""
    text = MODEL_MD.read_text()
    for test, start in TABLE_ROWS.items():
        row = next(line for line in text.splitlines() if line.startswith(start))
        diffs = [float(x) for x in re.findall(r"([+-]\d+\.\d) %", row.split("|")[-2])]
        assert diffs[:2] == [DOCUMENTED_DIFFERENCE_PCT[test, "rule"], DOCUMENTED_DIFFERENCE_PCT[test, "aecms"]], row


def test_calibrated_auxiliary_load_is_inside_its_documented_range():
    """The one fitted figure (docs/model.md, "Engine starts and auxiliary load") stays inside its range."""
    aux = SIM.vehicle.battery.aux_power_w
    assert AUX_RANGE_W[0] <= aux <= AUX_RANGE_W[1]
    assert f"{AUX_RANGE_W[0]:.0f}-{AUX_RANGE_W[1]:.0f} W" in MODEL_MD.read_text()
