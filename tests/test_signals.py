"""SIGINT and SIGTERM stop ``phev-marl train`` at any moment with one line and exit code 130 or 143.

Each test runs the console script's path (``python -m phev_marl.cli train``) in a subprocess and
signals it during start-up (the imports, building the trainer, the numba compile) or training, once
or twice: never a traceback, the run dir's files whole (config and metrics parse, the checkpoint
loads), no temporary file and no lock left.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from phev_marl._signals import SignalStop, deferred, graceful, handle_signals
from phev_marl.train.policy import checkpoint_path, read_checkpoint

REPO = Path(__file__).resolve().parents[1]
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
# The reliability tests' Ctrl-C run: smoke with 4 vehicles, updates from the third batch, no end.
TRAIN = ["trainer=smoke", "logger=none", "env.num_envs=4", "trainer.frames_per_batch=40", "trainer.learning_starts=100",
         "agent.batch_size=64", "trainer.episodes=100000"]


class _Run:
    """A ``phev-marl train`` subprocess in its own process group, its output in files."""

    def __init__(self, tmp: Path, *extra: str, env: dict[str, str] | None = None) -> None:
        self.run = tmp / "run"
        self.out, self.err = tmp / "stdout.txt", tmp / "stderr.txt"
        with open(self.out, "w") as out, open(self.err, "w") as err:
            self.proc = subprocess.Popen([sys.executable, "-m", "phev_marl.cli", "train", *TRAIN, *extra,
                                          f"hydra.run.dir={self.run}"], cwd=REPO, stdout=out, stderr=err,
                                         env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                                         start_new_session=True)

    def stderr(self) -> str:
        return self.err.read_text()

    def wait_for(self, what: str, ready, timeout_s: float = 240.0) -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.proc.poll() is not None:
                raise AssertionError(f"ended before {what}: {self.proc.returncode}\n{self.stderr()}")
            if ready():
                return
            time.sleep(0.02)
        self.proc.kill()
        raise AssertionError(f"no {what} in {timeout_s} s")

    def handler_installed(self) -> bool:
        """The process catches SIGTERM (Python's default leaves it alone): phev-marl's handler is in."""
        try:
            status = Path(f"/proc/{self.proc.pid}/status").read_text()
        except OSError:
            return False
        caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
        return bool(caught >> (signal.SIGTERM - 1) & 1)

    def episodes(self) -> int:
        try:
            return int(json.loads((self.run / "metrics.json").read_text()).get("episodes", 0))
        except (OSError, ValueError):
            return 0

    def finish(self, signum: int) -> str:
        try:
            self.proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise
        err = self.stderr()
        assert self.proc.returncode == CODES[signum], err
        assert "Traceback" not in err and "Exception ignored" not in err, err
        _assert_whole(self.run)
        return err


def _assert_whole(run: Path) -> None:
    """Every file of the run dir reads back; nothing half-written or held is left."""
    if not run.exists():
        return
    assert not (run / ".lock").exists(), "the run dir's lock goes with the stopped training"
    assert sorted(p.name for p in run.rglob("*.tmp")) == []
    for path in [run / "config.yaml", *sorted((run / ".hydra").glob("*.yaml"))]:
        if path.exists():
            OmegaConf.load(path)
    if (run / "metrics.json").exists():
        json.loads((run / "metrics.json").read_text())
    if checkpoint_path(run).exists():
        read_checkpoint(checkpoint_path(run))


def _numba_compiling(run: _Run) -> bool:
    return "compiling the simulator" in run.stderr()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("phase", ["imports", "after 1.5 s", "building", "numba compile"])
def test_signal_during_start_up_stops_with_one_line(tmp_path, signum, phase) -> None:
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba")} if phase == "numba compile" else None  # no cached kernel
    run = _Run(tmp_path, env=env)
    run.wait_for("handler", run.handler_installed, 60)
    if phase == "imports":
        time.sleep(0.2)
    elif phase == "after 1.5 s":
        time.sleep(1.5)
    elif phase == "building":
        run.wait_for("lock", (run.run / ".lock").exists)
    else:
        run.wait_for("compile", lambda: _numba_compiling(run))
        time.sleep(1.0)
    run.proc.send_signal(signum)
    err = run.finish(signum)
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"phev-marl train: {signal.Signals(signum).name} received; stopped at once") or \
        last.startswith(f"phev-marl train: interrupted: {signal.Signals(signum).name}"), err


@pytest.mark.parametrize("signum,gap_s,group", [(signal.SIGINT, 0.4, True), (signal.SIGTERM, 1.0, False),
                                                 pytest.param(signal.SIGINT, 1.0, False, marks=pytest.mark.slow),
                                                 pytest.param(signal.SIGTERM, 0.4, True, marks=pytest.mark.slow)])
def test_second_signal_during_training_stops_at_once_with_one_line(tmp_path, signum, gap_s, group) -> None:
    """``group``: the signal goes to the process group, as Ctrl-C in a terminal does, so that the
    baselines' worker process gets it too (it ignores SIGINT; the trainer stops it)."""
    run = _Run(tmp_path, *(["trainer.compare_baselines=true"] if group else []))
    run.wait_for("episodes", lambda: run.episodes() >= 4)
    send = (lambda: os.killpg(run.proc.pid, signum)) if group else (lambda: run.proc.send_signal(signum))
    send()
    time.sleep(gap_s)
    if run.proc.poll() is None:
        send()
    err = run.finish(signum)
    assert err.count("received; stopping after this round of updates") == 1, err
    assert json.loads((run.run / "metrics.json").read_text())["status"] == "interrupted"
    assert read_checkpoint(checkpoint_path(run.run))["episode"] >= 4


# -- the handler itself, in this process ---------------------------------------------------------------


def test_first_signal_calls_back_a_graceful_section_and_the_second_stops_at_once() -> None:
    seen: list[int] = []
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SignalStop) as info:
        with graceful(seen.append):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            assert seen == [signal.SIGTERM]
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
    assert info.value.exit_code == 143, "the first signal names the stop"
    assert signal.getsignal(signal.SIGTERM) is before, "a library caller gets its handlers back"


def test_a_deferred_section_is_not_cut_and_the_signal_acts_at_its_end() -> None:
    done = []
    with pytest.raises(SignalStop):
        with handle_signals():
            with deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
                done.append(True)
    assert done == [True]
