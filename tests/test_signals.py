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
from tiny_runs import SMOKE

REPO = Path(__file__).resolve().parents[1]
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
# The reliability tests' Ctrl-C run: smoke with 4 vehicles, updates from the third batch, no end.
TRAIN = [*SMOKE, "trainer.learning_starts=100", "agent.batch_size=64", "trainer.episodes=100000"]


# The console script, with every checkpoint written after a signal taking 3 s (a slow disk): a second
# signal then comes while the first one's checkpoint is being written.
SLOW_SAVE = """import sys, time
import phev_marl.train.trainer as trainer
from phev_marl._signals import stop_requested
from phev_marl.cli import main
save = trainer.save
def slow(*args, **kwargs):
    if stop_requested() is not None:
        time.sleep(3.0)
    save(*args, **kwargs)
trainer.save = slow
sys.exit(main(sys.argv[1:]))
"""
_RUNNING: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_run_left():
    yield
    while _RUNNING:
        proc = _RUNNING.pop()
        if proc.poll() is None:
            proc.kill()
            proc.wait()


class _Run:
    """A ``phev-marl train`` subprocess in its own process group, its output in files."""

    def __init__(self, tmp: Path, *extra: str, env: dict[str, str] | None = None, slow_save: bool = False) -> None:
        self.run = tmp / "run"
        self.out, self.err = tmp / "stdout.txt", tmp / "stderr.txt"
        entry = ["-c", SLOW_SAVE] if slow_save else ["-m", "phev_marl.cli"]
        with open(self.out, "w") as out, open(self.err, "w") as err:
            self.proc = subprocess.Popen([sys.executable, *entry, "train", *TRAIN, *extra, f"hydra.run.dir={self.run}"],
                                         cwd=REPO, stdout=out, stderr=err,
                                         env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
                                         start_new_session=True)
        _RUNNING.append(self.proc)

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


FAST_START = {("imports", signal.SIGINT), ("after 1.5 s", signal.SIGTERM), ("building", signal.SIGINT),
              ("numba compile", signal.SIGTERM)}


@pytest.mark.parametrize("phase,signum", [
    pytest.param(phase, signum, id=f"{phase}-{signal.Signals(signum).name}",
                 marks=[] if (phase, signum) in FAST_START else [pytest.mark.slow])
    for phase in ("imports", "after 1.5 s", "building", "numba compile") for signum in (signal.SIGINT, signal.SIGTERM)])
def test_signal_during_start_up_stops_with_one_line(tmp_path, phase, signum) -> None:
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


@pytest.mark.parametrize("signum,gap_s,group,slow_save", [
    pytest.param(signal.SIGTERM, 1.0, False, True, id="SIGTERM-1.0s-mid-checkpoint"),
    pytest.param(signal.SIGINT, 0.4, True, True, id="SIGINT-0.4s-group-mid-checkpoint", marks=pytest.mark.slow),
    pytest.param(signal.SIGINT, 1.0, False, False, id="SIGINT-1.0s", marks=pytest.mark.slow),
    pytest.param(signal.SIGTERM, 0.4, True, False, id="SIGTERM-0.4s-group", marks=pytest.mark.slow)])
def test_second_signal_during_training_stops_at_once_with_one_line(tmp_path, signum, gap_s, group, slow_save) -> None:
    """``group``: the signals go to the process group, as Ctrl-C in a terminal does, so that the
    baselines' worker process gets them too (it ignores SIGINT; the trainer stops it). ``slow_save``:
    the second signal comes while the first one's checkpoint is written; else wherever it falls."""
    run = _Run(tmp_path, *(["trainer.compare_baselines=true"] if group else []), slow_save=slow_save)
    run.wait_for("a checkpoint", lambda: run.episodes() >= 4 and checkpoint_path(run.run).exists())
    send = (lambda: os.killpg(run.proc.pid, signum)) if group else (lambda: run.proc.send_signal(signum))
    send()
    time.sleep(gap_s)
    if run.proc.poll() is None:
        send()
    err = run.finish(signum)
    assert err.count("received; stopping after this round of updates") == 1, err
    metrics = json.loads((run.run / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    assert read_checkpoint(checkpoint_path(run.run))["episode"] >= 4
    if slow_save:  # stopped at once, in the middle of writing the checkpoint: the last one stays
        last = err.strip().splitlines()[-1]
        assert last.startswith(f"phev-marl train: {signal.Signals(signum).name} received; stopped at once; ") and \
            "trainer.resume=true" in last, err
        assert metrics["error"].startswith("stopped at once by a second signal")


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


def test_a_stop_a_library_turned_into_its_own_error_keeps_the_signal_code(monkeypatch, capsys) -> None:
    """A signal raised inside a library that reports it as its own error (Hydra does so inside its
    config composition: exit 1 with a message) still ends ``phev-marl`` with the signal's code."""
    import types

    import phev_marl.cli as cli

    def swallowing_command(argv):  # noqa: ARG001
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler raises here
        except BaseException:  # noqa: BLE001 - what the library does
            print("library: 'NoneType' object has no attribute '_invalidate_flags_cache'", file=sys.stderr)
            return 1
        return 0

    module = types.ModuleType("phev_marl_test_swallowing_command")
    module.main = swallowing_command
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(cli.COMMANDS, "swallow", (module.__name__, "main", "a command whose library swallows the stop"))
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert cli.main(["swallow"]) == 143
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    assert capsys.readouterr().err.splitlines()[-1] == "phev-marl swallow: SIGTERM received; stopped at once"
