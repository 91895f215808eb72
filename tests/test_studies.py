"""``phev-marl studies``: the five studies' commands compose, finished studies are kept, bad arguments
are refused before anything runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from phev_marl.analysis.studies import STUDIES, study_command, studies_main
from phev_marl.train.config import register_configs, validate

CONF = Path(__file__).resolve().parents[1] / "conf"


def test_dry_run_prints_one_train_command_per_study(capsys) -> None:
    assert studies_main(["dry_run=true", "seeds=0,1", "n_jobs=3", "train.trainer=smoke"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(STUDIES)
    for line, (name, overrides) in zip(lines, STUDIES.items()):
        assert line.startswith("phev-marl train ")
        assert all(o in line.split() for o in overrides)
        assert f"hydra.sweep.dir=multirun/{name}" in line
        assert "seed=0,1" in line and "hydra.launcher.n_jobs=3" in line and line.endswith("trainer=smoke")


@pytest.mark.parametrize("study", list(STUDIES))
def test_each_study_composes_and_validates(study) -> None:
    """The overrides of each study (the first value of each swept key) give a valid training config."""
    cmd = study_command(study, Path("sweep"), [0], 1)
    overrides = [o.split(",")[0] for o in cmd[cmd.index("train") + 1:] if o != "-m" and not o.startswith("hydra.")]
    register_configs()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = compose(config_name="config", overrides=overrides)
    finally:
        GlobalHydra.instance().clear()
    validate(cfg)
    assert cfg.seed == 0


def _finished_sweep(root: Path, study: str, status: str = "done") -> Path:
    sweep = root / study
    (sweep / "0").mkdir(parents=True)
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    (sweep / "0" / "metrics.json").write_text(json.dumps({"status": status}))
    return sweep


def test_a_finished_study_is_kept_and_timed(tmp_path, capsys) -> None:
    _finished_sweep(tmp_path, "ou_noise")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert studies_main(["studies=ou_noise", f"out={tmp_path}", "report=false"]) == 0
    assert "holds a finished multirun; kept" in capsys.readouterr().out
    after = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert after == sorted([*before, Path("wall_times.json")])  # nothing trained, nothing else written
    assert set(json.loads((tmp_path / "wall_times.json").read_text())) == {"total", "this_command"}


def test_a_kept_study_keeps_its_recorded_wall_time(tmp_path) -> None:
    _finished_sweep(tmp_path, "ou_noise")
    (tmp_path / "wall_times.json").write_text(json.dumps({"ou_noise": 1151.0, "total": 1151.0}))
    assert studies_main(["studies=ou_noise", f"out={tmp_path}", "report=false"]) == 0
    wall = json.loads((tmp_path / "wall_times.json").read_text())
    assert wall["ou_noise"] == 1151.0 and wall["total"] == 1151.0


@pytest.mark.parametrize("argv,message", [
    (["studies=atlantis"], "studies must be some of"),
    (["studies="], "studies must be some of"),
    (["seeds=-1"], "seeds must be integers"),
    (["seeds=a"], "seeds must be an integer"),
    (["n_jobs=0"], "n_jobs must be an integer >= 1"),
    (["dry_run=maybe"], "dry_run"),
    (["bogus=1"], "bogus"),
])
def test_bad_arguments_are_refused_before_anything_runs(tmp_path, capsys, argv, message) -> None:
    out = tmp_path / "out"
    assert studies_main([*argv, f"out={out}"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_an_unwritable_out_is_refused(tmp_path, capsys) -> None:
    (tmp_path / "file").write_text("")
    assert studies_main([f"out={tmp_path / 'file'}"]) == 2
    assert "out=" in capsys.readouterr().err


def _stopped_sweep(root: Path, study: str) -> Path:
    """A study stopped in its second job: ``multirun.yaml`` sweeps two seeds, job 0 done, job 1 unfinished."""
    sweep = root / study
    for job, status in (("0", "done"), ("1", "running")):
        (sweep / job).mkdir(parents=True)
        (sweep / job / "metrics.json").write_text(json.dumps({"status": status}))
    (sweep / "multirun.yaml").write_text("hydra:\n  overrides:\n    task:\n    - seed=0,1\n")
    return sweep


def test_a_stopped_study_goes_on_with_its_unfinished_jobs(tmp_path, capsys, monkeypatch) -> None:
    """Its finished jobs stay for the trainer to keep (trainer.keep_finished=true); the unfinished ones'
    run dirs move to stopped/ and train again. A multirun that stopped before its last job started is
    not taken for finished either."""
    sweep = _stopped_sweep(tmp_path, "ou_noise")
    calls = []
    monkeypatch.setattr("phev_marl.analysis.studies.subprocess.call", lambda cmd: calls.append(cmd) or 0)
    assert studies_main(["studies=ou_noise", f"out={tmp_path}", "report=false"]) == 0
    assert "1 unfinished job(s) moved to" in capsys.readouterr().out
    assert sorted(p.name for p in sweep.iterdir()) == ["0", "multirun.yaml", "stopped"]
    assert (sweep / "stopped" / "1" / "metrics.json").is_file()
    assert len(calls) == 1 and "trainer.keep_finished=true" in calls[0]
    first = json.loads((tmp_path / "wall_times.json").read_text())["ou_noise"]
    (sweep / "1").mkdir()  # as if job 1 had been started and stopped again: set aside beside the first
    (tmp_path / "ou_noise" / "1" / "metrics.json").write_text(json.dumps({"status": "interrupted"}))
    assert studies_main(["studies=ou_noise", f"out={tmp_path}", "report=false"]) == 0
    assert sorted(p.name for p in (sweep / "stopped").iterdir()) == ["1", "1-2"]
    assert json.loads((tmp_path / "wall_times.json").read_text())["ou_noise"] >= first  # the time adds up
    # job 1 never started: two jobs expected, one there
    assert studies_main(["studies=ou_noise", f"out={tmp_path}", "report=false"]) == 0
    assert "holds a finished multirun" not in capsys.readouterr().out and len(calls) == 3


def test_a_stopped_study_whose_job_still_trains_is_left_alone(tmp_path, capsys, monkeypatch) -> None:
    import os
    import socket

    from phev_marl.train.lock import LOCK_FILE, _proc_start

    sweep = _stopped_sweep(tmp_path, "ou_noise")
    owner = {"pid": os.getpid(), "host": socket.gethostname(), "proc_start": _proc_start(os.getpid())}
    (sweep / "1" / LOCK_FILE).write_text(json.dumps(owner))
    monkeypatch.setattr("phev_marl.analysis.studies.subprocess.call", lambda cmd: pytest.fail("trained"))
    assert studies_main(["studies=ou_noise", f"out={tmp_path}", "report=false"]) == 1
    assert "is being trained by another process" in capsys.readouterr().err
    assert (sweep / "1" / "metrics.json").is_file() and not (sweep / "stopped").exists()


def test_a_stopped_command_keeps_the_wall_time_it_measured(tmp_path, monkeypatch) -> None:
    def stopped(cmd):
        raise KeyboardInterrupt

    monkeypatch.setattr("phev_marl.analysis.studies.subprocess.call", stopped)
    with pytest.raises(KeyboardInterrupt):
        studies_main(["studies=ou_noise", f"out={tmp_path}", "report=false"])
    wall = json.loads((tmp_path / "wall_times.json").read_text())
    assert set(wall) == {"ou_noise", "total", "this_command"} and wall["ou_noise"] >= 0.0
