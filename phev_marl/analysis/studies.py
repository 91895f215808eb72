"""``phev-marl studies``: the paper's five studies in one command: five Hydra multiruns, then the report.

    phev-marl studies                                  # all five, seeds 0-4, two jobs at a time
    phev-marl studies studies=systems,ou_noise out=multirun n_jobs=4
    phev-marl studies dry_run=true                     # print the commands, run nothing
    phev-marl studies train.trainer=smoke seeds=0      # any train override, given to every job

Each study is one ``phev-marl train`` multirun (a child process, so that each study's Hydra run is
fresh) into ``<out>/<study>``, with the seed axis and the joblib launcher added; a study whose sweep
dir already holds a finished multirun (``multirun.yaml`` and every job's ``metrics.json`` with
status ``done``) is not trained again unless ``rerun=true``. A stopped study goes on with its other
jobs: its jobs run with ``trainer.keep_finished=true`` (a job whose run dir holds its finished run is
kept), and the run dirs of its unfinished jobs are first moved to ``<out>/<study>/stopped/`` (kept, not
deleted) so that they train again from their start. Then ``phev-marl report`` writes the
tables, verdicts and figures of every trained study into ``report`` (default ``<out>/report``).
The wall time of each study (kept from an earlier command for a kept study; a continued study adds
this command's time to what the earlier ones recorded), their sum (``total``) and this command's
(``this_command``) go to ``<out>/wall_times.json`` after every study and are printed.

Example:
    >>> studies_main(["dry_run=true", "studies=systems"])  # doctest: +SKIP
    0
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from phev_marl._cli_args import as_bool, as_int, as_list, keys, parse_overrides
from phev_marl._io import atomic_write_bytes, check_output
from phev_marl.analysis.sweep import expected_jobs
from phev_marl.train.lock import lock_alive, read_owner

__all__ = ["STUDIES", "study_command", "studies_main"]

STUDIES: dict[str, tuple[str, ...]] = {
    "critic_depth": ("experiment=critic_depth",),
    "learning_rate": ("experiment=learning_rate",),
    "ou_noise": ("experiment=ou_noise",),
    "relevance_ratio": ("experiment=relevance_ratio",),
    "systems": ("-m", "agent=iddpg,maddpg,single,joint", "run_name=systems"),
}
"""Each study's ``phev-marl train`` overrides (the experiment presets of ``conf/experiment/``; the
systems study is paper Table 8's four learners). docs/reproduction.md describes what each one varies."""


def study_command(study: str, sweep_dir: Path, seeds: Sequence[int], n_jobs: int,
                  train_overrides: Sequence[str] = ()) -> list[str]:
    """The child-process command line of one study's multirun."""
    if study not in STUDIES:
        raise ValueError(f"studies: unknown study {study!r}; expected some of {', '.join(STUDIES)}")
    launcher = ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={n_jobs}"] if n_jobs > 1 else []
    return [sys.executable, "-m", "phev_marl.cli", "train", *STUDIES[study],
            "seed=" + ",".join(str(s) for s in seeds), *launcher, "trainer.progress=false",
            "trainer.keep_finished=true", f"hydra.sweep.dir={sweep_dir}", *train_overrides]


def _job_dirs(sweep_dir: Path) -> list[Path]:
    if not sweep_dir.is_dir():
        return []
    return sorted((p for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name))


def _done(job: Path) -> bool:
    try:
        return json.loads((job / "metrics.json").read_text()).get("status") == "done"
    except (OSError, ValueError, AttributeError):
        return False


def _finished(sweep_dir: Path) -> bool:
    """Every job of the multirun in ``sweep_dir`` (as many as its ``multirun.yaml`` sweeps) is done."""
    if not (sweep_dir / "multirun.yaml").is_file():
        return False
    try:
        expected = len(expected_jobs(sweep_dir / "multirun.yaml"))
    except ValueError:
        return False
    jobs = _job_dirs(sweep_dir)
    return bool(jobs) and len(jobs) >= expected and all(_done(job) for job in jobs)


def _set_aside_unfinished(sweep_dir: Path) -> list[Path]:
    """Move the run dirs of a stopped study's unfinished jobs to ``<sweep_dir>/stopped/`` (a job that
    holds a live training's lock is an error: another command trains it)."""
    moved = []
    for job in _job_dirs(sweep_dir):
        if _done(job):
            continue
        owner = read_owner(job)
        if owner is not None and lock_alive(owner):
            raise ValueError(f"{job} is being trained by another process ({owner.get('pid')}); wait for it or stop it")
        target = sweep_dir / "stopped" / job.name
        n = 1
        while target.exists():
            n += 1
            target = sweep_dir / "stopped" / f"{job.name}-{n}"
        target.parent.mkdir(exist_ok=True)
        shutil.move(str(job), str(target))
        moved.append(target)
    return moved


def _read_wall_times(path: Path) -> dict[str, float]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return {k: float(v) for k, v in data.items() if k in STUDIES and isinstance(v, (int, float))} \
        if isinstance(data, dict) else {}


def _save_wall_times(out: Path, wall: dict[str, float], start: float) -> None:
    """``<out>/wall_times.json``: each study's wall time, their sum and this command's so far (written
    after every study, so that a stopped command keeps what it measured)."""
    wall["this_command"] = round(time.perf_counter() - start, 1)
    wall["total"] = round(float(sum(v for k, v in wall.items() if k in STUDIES)), 1)
    atomic_write_bytes(out / "wall_times.json", (json.dumps(wall, indent=2) + "\n").encode())


def studies_main(argv: Sequence[str]) -> int:
    """Run ``phev-marl studies key=value ...``; return the exit code (0: every study trained and
    reported; 1: a study's multirun failed, the others still ran; 2: a bad argument)."""
    try:
        argv = list(argv)
        train_overrides = [a[len("train."):] for a in argv if a.startswith("train.")]  # Hydra's own syntax, as is
        args = parse_overrides([a for a in argv if not a.startswith("train.")], keys("studies"), example="studies=systems,ou_noise seeds=0,1,2,3,4 n_jobs=2")
        names = as_list(args.get("studies", ",".join(STUDIES)))
        unknown = [n for n in names if n not in STUDIES]
        if unknown or not names:
            raise ValueError(f"studies must be some of {','.join(STUDIES)}, got {args.get('studies')!r}")
        seeds = [as_int("seeds", s) for s in as_list(args.get("seeds", "0,1,2,3,4"))]
        if not seeds or any(s < 0 or s >= 2**32 for s in seeds):
            raise ValueError(f"seeds must be integers in [0, 2**32), comma-separated; got {args.get('seeds')!r}")
        n_jobs = as_int("n_jobs", args.get("n_jobs", "2"))
        if n_jobs < 1:
            raise ValueError(f"n_jobs must be an integer >= 1, got {n_jobs}")
        dry_run = as_bool("dry_run", args.get("dry_run", "false"))
        rerun = as_bool("rerun", args.get("rerun", "false"))
        report = as_bool("report", args.get("report", "true"))
        out = Path(args.get("out", "multirun"))
        report_dir = Path(args.get("report_dir", out / "report"))
        commands = {n: study_command(n, out / n, seeds, n_jobs, train_overrides) for n in names}
        if dry_run:
            for cmd in commands.values():
                print(" ".join(["phev-marl", *cmd[3:]]))
            return 0
        check_output(out, "out", folder=True)
        check_output(report_dir, "report_dir", folder=True, create=False)  # created by the report
    except ValueError as exc:
        print(f"phev-marl studies: {exc}", file=sys.stderr)
        return 2
    wall = _read_wall_times(out / "wall_times.json")  # a kept study keeps the time it took when it ran
    failed: list[str] = []
    start = time.perf_counter()
    for name, cmd in commands.items():
        if not rerun and _finished(out / name):
            print(f"{name}: {out / name} holds a finished multirun; kept (rerun=true trains it again)", flush=True)
            continue
        try:
            moved = _set_aside_unfinished(out / name)
        except (OSError, ValueError) as exc:
            print(f"phev-marl studies: {name}: {exc}", file=sys.stderr)
            failed.append(name)
            continue
        if moved:
            print(f"{name}: a stopped study; {len(moved)} unfinished job(s) moved to {out / name / 'stopped'}, "
                  "its finished jobs kept", flush=True)
        print(f"{name}: {' '.join(['phev-marl', *cmd[3:]])}", flush=True)
        # A continued study's time adds to what its earlier commands recorded (a stopped one records its part).
        before = wall.get(name, 0.0) if any(_done(job) for job in _job_dirs(out / name)) else 0.0
        t0 = time.perf_counter()
        try:
            rc = subprocess.call(cmd)
        finally:
            wall[name] = round(before + time.perf_counter() - t0, 1)
            _save_wall_times(out, wall, start)
        print(f"{name}: exit {rc}, {wall[name]:.0f} s", flush=True)
        if rc:
            failed.append(name)
            if rc in (130, 143):  # the user stopped it: stop here too
                return rc
    _save_wall_times(out, wall, start)
    print(f"wall times [s]: {json.dumps(wall)} ({out / 'wall_times.json'})", flush=True)
    if report:
        done = [str(out / n) for n in names if _finished(out / n)]
        if done:  # `phev-marl report` in a child process too (it belongs to the CLI layer, above this one)
            rc = subprocess.call([sys.executable, "-m", "phev_marl.cli", "report", f"sweep_dir={','.join(done)}",
                                  f"out={report_dir}"])
            if rc:
                return rc
    return 1 if failed else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(studies_main(sys.argv[1:]))
