"""``phev_marl.evaluation.evaluate_policy`` and ``phev-marl compare policies.<name>=...``: any policy's
comparison table, with the same numbers as ``compare`` gives the trained run.

The bar: the trainer's exported default policy, scored by ``evaluate_policy`` (its cases driven in
batches), gives ``compare``'s rows for the run (``runs.multi_agent=RUN``, one drive per case) to 1e-9.
"""

from __future__ import annotations

import csv
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from phev_marl.control import ExportedPolicy
from phev_marl.control.dp import DPConfig
from phev_marl.control.policy_function import FunctionPolicy, actions_function
from phev_marl.cycles import load
from phev_marl.envs import EnvOptions
from phev_marl.evaluation import compare, evaluate_policy, markdown_table
from phev_marl.evaluation.cli import compare_main
from phev_marl.sim import simulate
from phev_marl.train.export import export_main
from phev_marl.train.trainer import Trainer

from test_train import tiny_cfg

DP = DPConfig(soc_step=1e-3, n_u1=11, n_u2=11)
NUMERIC = ("fuel_l_per_100km", "fuel_corrected_l_per_100km", "soc_end", "soc_error_pct", "gap_to_dp_same_soc_pct",
           "fuel_dp_same_soc_l_per_100km", "saving_pct", "saving_corrected_pct", "gap_to_dp_pct",
           "engine_starts_per_km", "engine_starts", "rank")


def _cycles():
    # two of one length (driven in one batch) and one of another (a batch of its own)
    return [load("udds").segment(0, 120), load("wltc").segment(0, 120), load("udds").segment(200, 290)]


@pytest.fixture(scope="module")
def exported_run(tmp_path_factory) -> tuple[Path, Path]:
    """A tiny trained run of the default env (3 episodes of 40 steps) and its exported numpy policy."""
    run = tmp_path_factory.mktemp("harness") / "run"
    torch.set_num_threads(1)
    Trainer(tiny_cfg(**{"logger.backend": "none"}), run).train()
    out = run.parent / "policy.npz"
    assert export_main([f"run_dir={run}", "format=numpy", f"out={out}"]) == 0
    return run, out


def _same(a: dict, b: dict) -> None:
    for key in NUMERIC:
        x, y = float(a[key]), float(b[key])
        assert (math.isnan(x) and math.isnan(y)) or abs(x - y) <= 1e-9, (key, a["method"], x, y)


def test_evaluate_policy_on_the_exported_policy_gives_compares_numbers(exported_run, tmp_path) -> None:
    run, npz = exported_run
    cycles, socs = _cycles(), [0.27, 0.3]
    ref = compare(["rule", "aecms", "dp", "multi"], cycles, socs, tmp_path / "cmp", runs={"multi_agent": run},
                  dp_config=DP, plots=False)
    got = evaluate_policy(npz, cycles=cycles, initial_socs=socs, dp_config=DP, name="exported")
    learned = {"exported": "multi"}
    assert [(learned.get(r["method"], r["method"]), r["cycle"], r["initial_soc"]) for r in got] == \
        [(r["method"], r["cycle"], r["initial_soc"]) for r in ref]
    for a, b in zip(got, ref):
        _same(a, b)
    assert {r["detail"] for r in got if r["method"] == "exported"} == {"batched: 4 drives at once",
                                                                   "batched: 2 drives at once"}
    # a plain function over its actions, with the default env's options and the run's calibrated target, agrees too
    policy = ExportedPolicy.load(npz)
    assert policy.options == EnvOptions()
    fn = FunctionPolicy(lambda obs: policy.act(obs), soc_ref_shift=policy.soc_ref_shift, name="fn")
    as_fn = evaluate_policy(fn, cycles=cycles[:1], initial_socs=socs, dp_config=DP, name="fn")
    for a, b in zip([r for r in as_fn if r["method"] == "fn"], [r for r in got if r["method"] == "exported"][:2]):
        _same(a, b)
    # decided on the whole batch: the same drives to float32 round-off of the actions, not bit for bit
    whole = evaluate_policy(npz, cycles=cycles[:2], initial_socs=socs, dp_config=DP, baselines=(),
                            name="exported", decide_per_row=False)
    for a, b in zip(whole, [r for r in got if r["method"] == "exported"]):
        assert a["fuel_l_per_100km"] == pytest.approx(b["fuel_l_per_100km"], rel=1e-6)
    table = markdown_table(got)
    assert "Same-SoC gap to DP (%)" in table.splitlines()[6] and "| exported |" in table


def test_cli_scores_an_exported_file_and_a_module_callable(exported_run, tmp_path, capsys, monkeypatch) -> None:
    _, npz = exported_run
    (tmp_path / "my_policies.py").write_text(textwrap.dedent("""\
        import numpy as np
        def ev_first(obs):
            return np.tile([-1.0, 1.0], (obs.shape[0], 1))
        def mg1_only(obs):
            return np.full(obs.shape[0], -1.0)
        """))
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    cyc = tmp_path / "short.csv"
    c = load("udds").segment(0, 80)
    cyc.write_text("time_s,speed_mps\n" + "".join(f"{t},{v}\n" for t, v in zip(c.time_s, c.speed_mps)))
    args = ["methods=rule,dp", f"cycles={cyc}", "initial_socs=0.28", f"out={out}", "plots=false", "verbose=false",
            "dp.soc_step=1e-3", "dp.n_u1=11", "dp.n_u2=11", f"policies.exported={npz}",
            "policies.ev=my_policies:ev_first", "policies.mg1=my_policies:mg1_only", "policies.mg1.system=single"]
    assert compare_main(args) == 0
    text = capsys.readouterr().out
    assert "Same-SoC gap to DP (%)" in text
    for name in ("exported", "ev", "mg1"):
        assert f"| {name} |" in text
    rows = {r["method"]: r for r in evaluate_policy(npz, cycles=[cyc], initial_socs=[0.28], dp_config=DP,
                                                    baselines=("rule", "dp"), name="exported")}
    with open(out / "compare.csv", newline="") as f:
        written = {r["method"]: r for r in csv.DictReader(f)}
    assert set(written) == {"rule", "dp", "exported", "ev", "mg1"}
    for key in ("fuel_corrected_l_per_100km", "gap_to_dp_same_soc_pct", "soc_end"):
        assert float(written["exported"][key]) == pytest.approx(rows["exported"][key], abs=1e-9)
    # errors name the key and the fix
    assert compare_main(args[:-3] + ["policies.x=my_policies:nope"]) == 2
    assert "has no attribute 'nope'" in capsys.readouterr().err
    assert compare_main(args[:-3] + ["policies.x=nowhere.txt"]) == 2
    assert "module:callable" in capsys.readouterr().err
    assert compare_main(args[:-3] + [f"policies.x={npz}", "policies.x.system=joint"]) == 2
    assert "carries its system" in capsys.readouterr().err
    assert compare_main(args[:-3] + ["policies.rule=my_policies:ev_first"]) == 2
    assert "other than the methods" in capsys.readouterr().err


class _SB3Like:
    """What Stable-Baselines3's ``predict`` looks like: (actions, state), and a ``deterministic`` flag."""

    def __init__(self) -> None:
        self.calls: list[bool] = []

    def predict(self, obs, deterministic=False):
        self.calls.append(deterministic)
        return np.tile(np.array([-1.0, 1.0], np.float32), (obs.shape[0], 1)), None


def test_policy_kinds_drive_the_same() -> None:
    """A plain function, an SB3-like model, a torch module, a per-agent dict: one drive."""
    cyc = load("udds").segment(0, 100)
    ev = lambda obs: np.tile([-1.0, 1.0], (obs.shape[0], 1))  # noqa: E731
    ref = simulate(FunctionPolicy(ev), cyc, 0.3).summary

    class Torchy(torch.nn.Module):
        def forward(self, x):
            return torch.stack([-torch.ones(x.shape[0]), torch.ones(x.shape[0])], dim=1)

    sb3 = _SB3Like()
    per_agent = {"mg1": lambda obs: -np.ones(obs.shape[0]), "mg2": lambda obs: np.ones((obs.shape[0], 1))}
    for policy in (sb3, Torchy(), per_agent):
        assert simulate(FunctionPolicy(policy), cyc, 0.3).summary == ref
    assert sb3.calls and all(sb3.calls)
    assert simulate(FunctionPolicy(lambda x: torch.stack([-torch.ones(len(x)), torch.ones(len(x))], 1), on="torch"),
                    cyc, 0.3).summary == ref
    assert isinstance(actions_function(per_agent), dict)


def test_bad_policies_are_named() -> None:
    cyc = load("udds").segment(0, 20)
    with pytest.raises(ValueError, match=r"shape \(1, 3\).*expected \(1, 2\)"):
        simulate(FunctionPolicy(lambda obs: np.zeros((obs.shape[0], 3))), cyc, 0.3)
    with pytest.raises(ValueError, match="NaN or inf"):
        simulate(FunctionPolicy(lambda obs: np.full((obs.shape[0], 2), np.nan)), cyc, 0.3)
    with pytest.raises(ValueError, match="needs mg2_rule"):
        FunctionPolicy(lambda obs: obs[:, 0], system="single")
    with pytest.raises(ValueError, match="needs system='multi'"):
        FunctionPolicy({"mg1": abs, "mg2": abs}, system="joint", mg2_rule=1.0)
    with pytest.raises(ValueError, match="keys 'mg1' and 'mg2'"):
        FunctionPolicy({"a": abs})
    with pytest.raises(ValueError, match="not a simulate controller|must be a function"):
        FunctionPolicy(42)
    with pytest.raises(ValueError, match="baselines: unknown method 'fuzzy'"):
        evaluate_policy(abs, cycles=[cyc], baselines=("fuzzy",))
