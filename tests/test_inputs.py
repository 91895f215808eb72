"""``compare``, ``evaluate`` and ``report`` check their inputs before any work.

Each case is a reproduction from the issue: on the code before the fix each was accepted, or failed
only after work had been done or files written. Run directories here are hand-made (config, metrics,
a checkpoint file): every check happens before a checkpoint is opened.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import yaml

from phev_marl.analysis.cli import report_main
from phev_marl.evaluation.cli import compare_main
from phev_marl.train import cli as train_cli
from phev_marl.train import policy
from phev_marl.train.rundir import check_run_dir, read_run


def _run_dir(root: Path, name: str, *, system: str = "multi", episodes: int = 4, target: int = 4,
             status: str = "done") -> Path:
    d = root / name
    (d / "checkpoints").mkdir(parents=True)
    (d / "checkpoints" / "last.pt").write_bytes(b"not loaded by the checks")
    cfg = {"agent": {"system": system}, "trainer": {"episodes": target, "eval_cycles": ["udds"]},
           "env": {"initial_soc": 0.28}, "vehicle": {"name": "immd_phev"}, "logger": {"backend": "none"}, "seed": 0}
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    (d / "metrics.json").write_text(json.dumps({"status": status, "episodes": episodes, "computation_time_s": 1.0,
                                                "eval": {"udds": {"fuel_l_per_100km": 4.0, "soc_end": 0.28}}}))
    return d


def _must_not_run(*args, **kwargs):  # noqa: ANN002, ANN003
    raise AssertionError("work started before the inputs were checked")


def _patch_evaluate_run(monkeypatch, fake) -> None:  # noqa: ANN001
    """Replace the evaluation wherever ``evaluate`` may look it up (imported lazily or at module top)."""
    monkeypatch.setattr(policy, "evaluate_run", fake)
    monkeypatch.setattr(train_cli, "evaluate_run", fake, raising=False)


# -- compare ------------------------------------------------------------------------------------------


def test_compare_rejects_a_run_of_another_system(tmp_path, capsys) -> None:
    multi = _run_dir(tmp_path, "multi_run", system="multi")
    out = tmp_path / "out"
    assert compare_main(["methods=rule,single", "cycles=udds", "initial_socs=0.28", f"out={out}",
                         f"runs.single_agent={multi}"]) == 2
    err = capsys.readouterr().err
    assert "runs.single_agent" in err and "agent.system=multi" in err and "not single" in err
    assert not out.exists(), "nothing is written for a rejected comparison"


@pytest.mark.parametrize("status,episodes,word", [("failed", 2, "failed"), ("running", 2, "unfinished")])
def test_compare_needs_allow_unfinished_for_a_failed_or_killed_run(tmp_path, capsys, status, episodes, word) -> None:
    run = _run_dir(tmp_path, "run", status=status, episodes=episodes, target=4)
    out = tmp_path / "out"
    assert compare_main(["methods=rule,multi", "cycles=udds", "initial_socs=0.28", f"out={out}",
                         f"runs.multi_agent={run}"]) == 2
    err = capsys.readouterr().err
    assert f"is {word}" in err and "allow_unfinished=true" in err
    assert not out.exists()
    # With the flag the same run passes the check (its last checkpoint would be used).
    assert check_run_dir(run, system="multi", allow_unfinished=True).status == word


def test_compare_multi_without_a_run_is_a_clear_error_before_any_output(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    assert compare_main(["methods=multi", "cycles=udds", "initial_socs=0.28", f"out={out}"]) == 2
    err = capsys.readouterr().err
    assert "nothing to compare" in err and "runs.multi_agent" in err
    assert not out.exists()


def test_compare_rejects_an_output_path_that_is_a_file(tmp_path, capsys, monkeypatch) -> None:
    cmp = sys.modules["phev_marl.evaluation.compare"]  # the package's ``compare`` is the function

    monkeypatch.setattr(cmp, "_run_method", _must_not_run)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert compare_main(["methods=rule", "cycles=udds", "initial_socs=0.28", f"out={blocker}/sub"]) == 2
    assert "out=" in capsys.readouterr().err


def test_compare_unknown_argument_writes_nothing(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    assert compare_main(["methods=rule", f"out={out}", "colour=red"]) == 2
    assert "colour" in capsys.readouterr().err and not out.exists()


# -- evaluate -----------------------------------------------------------------------------------------


def test_evaluate_creates_the_output_folder_before_the_evaluation(tmp_path, monkeypatch, capsys) -> None:
    run = _run_dir(tmp_path, "run")
    out = tmp_path / "missing" / "deeper" / "x.json"

    def fake_evaluate_run(run_dir, cycles, **kwargs):  # noqa: ANN001, ANN003
        assert out.parent.is_dir(), "the output folder exists before the evaluation runs"
        return {c: {k: 1.0 for k in policy.SUMMARY_KEYS} for c in cycles}

    _patch_evaluate_run(monkeypatch, fake_evaluate_run)
    assert train_cli.evaluate_main([f"run_dir={run}", "cycle=udds", f"out={out}"]) == 0
    assert json.loads(out.read_text())["udds"]["soc_end"] == 1.0


def test_evaluate_rejects_an_output_folder_it_cannot_make_before_the_evaluation(tmp_path, monkeypatch,
                                                                                capsys) -> None:
    run = _run_dir(tmp_path, "run")
    (tmp_path / "file").write_text("x")
    _patch_evaluate_run(monkeypatch, _must_not_run)
    assert train_cli.evaluate_main([f"run_dir={run}", "cycle=udds", f"out={tmp_path / 'file' / 'x.json'}"]) == 2
    assert "out" in capsys.readouterr().err


def test_evaluate_needs_allow_unfinished_for_an_unfinished_run(tmp_path, monkeypatch, capsys) -> None:
    run = _run_dir(tmp_path, "run", status="running", episodes=1, target=4)
    _patch_evaluate_run(monkeypatch, _must_not_run)
    assert train_cli.evaluate_main([f"run_dir={run}", "cycle=udds"]) == 2
    assert "allow_unfinished=true" in capsys.readouterr().err
    _patch_evaluate_run(monkeypatch,
                        lambda run_dir, cycles, **kw: {c: {k: 1.0 for k in policy.SUMMARY_KEYS} for c in cycles})
    assert train_cli.evaluate_main([f"run_dir={run}", "cycle=udds", "allow_unfinished=true"]) == 0


# -- report -------------------------------------------------------------------------------------------


def _sweep(tmp_path: Path) -> Path:
    sweep = tmp_path / "multirun"
    sweep.mkdir()
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"overrides": {"task": ["seed=0,1"]}}}))
    for num in (0, 1):
        d = _run_dir(sweep, str(num))
        (d / ".hydra").mkdir()
        (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"seed={num}"]))
    return sweep


def test_report_rejects_an_fe_cycle_the_sweep_did_not_evaluate_before_writing(tmp_path, capsys) -> None:
    sweep = _sweep(tmp_path)
    before = sorted(p.relative_to(sweep).as_posix() for p in sweep.rglob("*"))
    out = tmp_path / "report"
    assert report_main([f"sweep_dir={sweep}", f"out={out}", "fe_cycle=jc08", "figures=false"]) == 2
    err = capsys.readouterr().err
    assert "fe_cycle='jc08'" in err and "udds" in err
    assert not out.exists()
    assert sorted(p.relative_to(sweep).as_posix() for p in sweep.rglob("*")) == before


def test_report_std_from_error_names_the_key(tmp_path, capsys) -> None:
    assert report_main([f"sweep_dir={_sweep(tmp_path)}", "std_from=abc"]) == 2
    assert "std_from must be a number" in capsys.readouterr().err


# -- the one reader -----------------------------------------------------------------------------------


def test_read_run_judges_status_by_one_rule(tmp_path) -> None:
    assert read_run(_run_dir(tmp_path, "ok")).status == "ok"
    assert read_run(_run_dir(tmp_path, "short", episodes=2, status="interrupted")).status == "unfinished"
    assert read_run(_run_dir(tmp_path, "bad", status="failed")).status == "failed"
    bare = tmp_path / "bare"
    bare.mkdir()
    assert read_run(bare).status == "failed" and "no metrics.json" in read_run(bare).reason
