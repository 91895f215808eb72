"""One training owns a run directory at a time (``<run_dir>/.lock``, :mod:`phev_marl.train.lock`):
taken before anything is checked or written, given back on every way out, a stale one taken over, a
live one refusing a second training (exit 2, naming the owner) while readers go on.

Trainings are tiny (episodes of 20 steps, validation and evaluation on one case).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from phev_marl.cli import main as cli_main
from phev_marl.train.callbacks import Callback
from phev_marl.train.cli import train_main
from phev_marl.train.lock import LOCK_FILE, RunDirLocked, RunLock, StaleLockWarning, read_owner
from phev_marl.train.policy import checkpoint_path, read_checkpoint
from phev_marl.train.rundir import check_run_dir, read_run
from phev_marl.train.trainer import Trainer, TrainingInterrupted
from tiny_runs import SMOKE
from test_reliability import micro_cfg as reliability_cfg  # one micro config for the run-dir tests

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def micro_cfg(**over):
    """The reliability tests' micro run (episodes of 20 steps, one validation case), two episodes."""
    return reliability_cfg(**{"trainer.episodes": 2, **over})


def _files(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


class _SeesLock(Callback):
    def __init__(self) -> None:
        self.owner = None

    def on_train_start(self) -> None:
        self.owner = read_owner(self.trainer.run_dir)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _write_lock(run: Path, pid: int, host: str | None = None) -> None:
    run.mkdir(parents=True, exist_ok=True)
    owner = {"pid": pid, "host": host or socket.gethostname(), "started": "2026-01-01T00:00:00Z"}
    (run / LOCK_FILE).write_text(json.dumps(owner))


@pytest.fixture
def other_process():
    """A live process of this host that is not this one."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])
    yield proc
    proc.kill()
    proc.wait()


def test_lock_is_held_while_training_and_released_at_the_end(tmp_path) -> None:
    run = tmp_path / "run"
    sees = _SeesLock()
    trainer = Trainer(micro_cfg(), run, callbacks=[sees])
    owner = read_owner(run)
    assert owner["pid"] == os.getpid() and owner["host"] == socket.gethostname() and owner["started"]
    trainer.train()
    assert sees.owner == owner, "held during training"
    assert not (run / LOCK_FILE).exists()
    assert read_run(run).status == "ok"
    # a resume of the finished run takes and gives it back again
    Trainer(micro_cfg(**{"trainer.episodes": 4, "trainer.resume": True}), run).train()
    assert not (run / LOCK_FILE).exists()


def test_lock_is_released_when_training_raises(tmp_path, monkeypatch) -> None:
    run = tmp_path / "run"
    trainer = Trainer(micro_cfg(), run)

    def broken(self, batch):
        raise RuntimeError("boom")

    monkeypatch.setattr(Trainer, "_on_batch", broken)
    with pytest.raises(RuntimeError, match="boom"):
        trainer.train()
    assert not (run / LOCK_FILE).exists()
    assert json.loads((run / "metrics.json").read_text())["status"] == "failed"


class _Signals(Callback):
    def on_episodes_end(self, records) -> None:
        os.kill(os.getpid(), signal.SIGTERM)  # the trainer's handler: stop after this round


def test_lock_is_released_when_a_signal_stops_training(tmp_path) -> None:
    run = tmp_path / "run"
    trainer = Trainer(micro_cfg(**{"trainer.episodes": 50}), run, callbacks=[_Signals()])
    with pytest.raises(TrainingInterrupted) as info:
        trainer.train()
    assert info.value.exit_code == 143
    assert not (run / LOCK_FILE).exists()
    assert json.loads((run / "metrics.json").read_text())["status"] == "interrupted"


def test_a_refused_start_releases_the_lock_and_leaves_no_folder(tmp_path) -> None:
    with pytest.raises(ValueError, match="trainer.resume=true but"):
        Trainer(micro_cfg(**{"trainer.resume": True}), tmp_path / "new" / "run")
    assert not (tmp_path / "new").exists()


def test_stale_lock_is_taken_over_with_a_warning(tmp_path) -> None:
    run = tmp_path / "run"
    pid = _dead_pid()
    _write_lock(run, pid)
    with pytest.warns(StaleLockWarning, match=rf"stale lock of pid {pid} on host .*started 2026-01-01T00:00:00Z"):
        trainer = Trainer(micro_cfg(), run)
    assert read_owner(run)["pid"] == os.getpid()
    trainer.train()
    assert not (run / LOCK_FILE).exists()


def test_lock_of_a_dead_process_with_this_pid_is_stale(tmp_path) -> None:
    """After a restart (a container's training is often the same pid again), this process's own pid in a
    lock it does not hold is a dead owner's."""
    run = tmp_path / "run"
    _write_lock(run, os.getpid())
    with pytest.warns(StaleLockWarning):
        lock = RunLock(run)
        lock.acquire()
    with pytest.raises(RunDirLocked, match=rf"pid {os.getpid()}"):  # but held by this process, it is live
        RunLock(run).acquire()
    lock.release()


def test_live_lock_refuses_a_second_training_before_anything_changes(tmp_path, other_process, capsys) -> None:
    run = tmp_path / "run"
    Trainer(micro_cfg(), run).train()
    _write_lock(run, other_process.pid)
    before = _files(run)
    match = rf"in use by another training \(pid {other_process.pid} on host .*started 2026-01-01T00:00:00Z\)"
    with pytest.raises(RunDirLocked, match=match):
        Trainer(micro_cfg(**{"trainer.episodes": 4, "trainer.resume": True}), run)
    with pytest.raises(RunDirLocked, match=match):
        Trainer(micro_cfg(), run)
    assert _files(run) == before
    smoke = [*SMOKE, f"hydra.run.dir={run}"]
    for extra in ([], ["trainer.resume=true"]):
        assert train_main([*smoke, *extra]) == 2
        err = capsys.readouterr().err
        assert f"pid {other_process.pid}" in err and "2026-01-01T00:00:00Z" in err and "Traceback" not in err
        assert _files(run) == before
    # readers are not blocked by it
    assert check_run_dir(run).status == "ok"
    assert cli_main(["evaluate", f"run_dir={run}", "cycle=udds"]) == 0


def test_a_second_trainer_in_this_process_is_refused(tmp_path) -> None:
    run = tmp_path / "run"
    first = Trainer(micro_cfg(), run)
    with pytest.raises(RunDirLocked, match=rf"pid {os.getpid()}"):
        Trainer(micro_cfg(), run)
    first.train()
    assert not (run / LOCK_FILE).exists()


def test_lock_of_another_host_is_not_taken_over(tmp_path) -> None:
    run = tmp_path / "run"
    _write_lock(run, 1, host="elsewhere.invalid")
    with pytest.raises(RunDirLocked, match=r"pid 1 on host elsewhere.invalid.*delete .*\.lock"):
        Trainer(micro_cfg(), run)
    assert read_owner(run)["host"] == "elsewhere.invalid"


def test_two_trainings_into_one_run_dir_started_together(tmp_path) -> None:
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def start(seed: int) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "phev_marl.cli", "train", *SMOKE, "trainer.episodes=8",
                                 f"seed={seed}", f"hydra.run.dir={run}"],
                                cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    procs = {1: start(1), 2: start(2)}
    outs = {s: p.communicate(timeout=300) for s, p in procs.items()}
    codes = {s: p.returncode for s, p in procs.items()}
    assert sorted(codes.values()) == [0, 2], (codes, outs)
    winner = next(s for s, c in codes.items() if c == 0)
    loser = 3 - winner
    err = outs[loser][1]
    assert f"in use by another training (pid {procs[winner].pid} on host" in err, err
    assert "Traceback" not in err
    assert not (run / LOCK_FILE).exists()
    assert f"seed: {winner}\n" in (run / "config.yaml").read_text()
    assert read_checkpoint(checkpoint_path(run))["config"]["seed"] == winner
    assert read_run(run).status == "ok"


def test_unreadable_lock_is_not_taken_over(tmp_path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK_FILE).write_text("")
    with pytest.raises(RunDirLocked, match=r"locked by an unreadable .*\.lock; if no training runs into it, delete"):
        RunLock(run).acquire()
