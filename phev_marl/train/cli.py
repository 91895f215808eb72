"""``phev-marl train`` and ``phev-marl evaluate``.

``train`` hands its arguments to Hydra (``key=value`` overrides, ``-m`` for a multirun, group
choices such as ``agent=maddpg`` or ``experiment=critic_depth``); ``evaluate`` takes plain
``key=value`` arguments. Both return a process exit code: 0 on success, 2 for a rejected config or
argument (the message names the key), 1 for a failed run.

Example:
    >>> train_main(["trainer=smoke", "hydra.run.dir=/tmp/phev_smoke"])  # doctest: +SKIP
    0
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

import hydra
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import OmegaConf

from phev_marl._cli_args import as_bool, as_float, default, keys, parse_overrides
from phev_marl._io import RunFileError, atomic_write_bytes, check_output, os_error_line
from phev_marl.train.checks import check_override_types
from phev_marl.train.config import (ConfigError, TrainConfig, check_cycle_name, conf_search_path, register_configs,
                                    to_container, validate)
from phev_marl.train.config_help import register_help_resolver
from phev_marl.train.lock import LOCK_FILE
from phev_marl.train.rundir import REJECTED_FILE, check_run_dir, kept_run, run_files, start_problem

__all__ = ["conf_search_path", "evaluate_main", "train_main", "EXIT_BAD_CONFIG"]  # conf_search_path: re-exported

EXIT_BAD_CONFIG = 2
"""Exit code of a rejected config or argument."""


class _Exit(SystemExit):
    """Raised inside the Hydra task to leave with a clean message and exit code."""


def _task(cfg: Any) -> None:
    """The Hydra task: validate, then train in Hydra's output dir."""
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    # In a multirun a rejected job must fail alone (an exception), not end the sweep (SystemExit).
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        validate(cfg, overrides=list(hydra_cfg.overrides.task))
    except ConfigError as exc:
        _remove_if_empty(run_dir)
        if multirun:
            _reject_job(hydra_cfg, exc)
            return
        print(f"phev-marl train: invalid config: {exc}", file=sys.stderr)
        raise _Exit(EXIT_BAD_CONFIG) from None

    if cfg.trainer.keep_finished:
        kept, differs = kept_run(run_dir, yaml.safe_load(OmegaConf.to_yaml(OmegaConf.create(to_container(cfg)))))
        if kept:
            print(f"phev-marl train: {run_dir} holds this config's finished run; kept, not trained again "
                  "(trainer.keep_finished=true)")
            return
        if differs:
            print(f"phev-marl train: {run_dir} holds a finished run of another config (it differs in "
                  f"{', '.join(differs[:6])}{', ...' if len(differs) > 6 else ''}); not kept", file=sys.stderr)
    # Told before torch loads; a sweep's job hears it from the trainer (and fails alone), and a locked run
    # dir hears of its owner first.
    locked = (run_dir / LOCK_FILE).exists()
    problem = None if multirun or locked else start_problem(run_dir, bool(cfg.trainer.resume))
    if problem is not None:
        print(f"phev-marl train: {problem}", file=sys.stderr)
        _remove_if_empty(run_dir)
        raise _Exit(EXIT_BAD_CONFIG)

    from phev_marl.train.trainer import (NonFiniteError, RunDirLocked, Trainer, TrainerError,  # heavy: torch
                                         TrainingInterrupted)
    from phev_marl.train.logging import quiet_torchrl

    quiet_torchrl(hydra_cfg.verbose)  # TorchRL's INFO lines stay out of the run's output unless asked for

    try:
        trainer = Trainer(cfg, run_dir, hydra_cfg=HydraConfig.get())
    except (ConfigError, TrainerError, RunDirLocked, RunFileError, OSError) as exc:
        print(f"phev-marl train: {os_error_line(exc) if isinstance(exc, OSError) else exc}", file=sys.stderr)
        _remove_if_empty(run_dir)
        if multirun:
            raise
        raise _Exit(EXIT_BAD_CONFIG) from None
    worker = None
    try:
        if cfg.trainer.compare_baselines:  # the rule-based and DP rows do not depend on the policy: computed meanwhile
            from phev_marl.train.baselines import BaselineWorker
            from phev_marl.train.policy import SUMMARY_KEYS

            worker = BaselineWorker([str(c) for c in cfg.trainer.eval_cycles], trainer.eval_soc,
                                    str(cfg.vehicle.name), SUMMARY_KEYS)
        result = trainer.train()
        print(result.table())
        if worker is not None:
            rows = worker.result()
            if rows is None:
                print(f"phev-marl train: baseline rows computed here ({worker.error})", file=sys.stderr)
            print(result.baseline_table(rows))
        print(f"run dir: {run_dir}")
    except TrainingInterrupted as exc:
        print(f"phev-marl train: interrupted: {exc}", file=sys.stderr)
        raise _Exit(exc.exit_code) from None
    except NonFiniteError as exc:
        print(f"phev-marl train: stopped: {exc}", file=sys.stderr)
        raise _Exit(1) from None
    except OSError as exc:  # a full disk, a run dir made read-only while it trains
        print(f"phev-marl train: stopped: {os_error_line(exc)}", file=sys.stderr)
        raise _Exit(EXIT_BAD_CONFIG) from None
    finally:
        if worker is not None:  # a run that stops early prints no baselines (a no-op once collected)
            worker.stop()


_rejected_in_process: list[dict[str, Any]] = []


def _restore_root_logger(handlers: list[logging.Handler], level: int) -> None:
    """The root logger as it was before Hydra configured it for the job: Hydra's handlers (the job's log
    file in the run dir, a console handler on the stderr of the moment) are closed and removed. Without
    this, a process that trains again (a notebook, the tests) logs into a run dir that a rejected config
    removed, or into a stderr that was replaced since."""
    root = logging.getLogger()
    for handler in root.handlers[:]:
        if handler not in handlers:
            root.removeHandler(handler)
            handler.close()
    for handler in handlers:
        if handler not in root.handlers:
            root.addHandler(handler)
    root.setLevel(level)


def _reject_job(hydra_cfg: Any, exc: Exception) -> None:
    """A sweep job with an invalid config: report it as *rejected* (not failed), record it in
    ``<sweep dir>/rejected.json`` and leave no run dir; the other jobs go on."""
    entry = {"job": int(hydra_cfg.job.num), "overrides": list(hydra_cfg.overrides.task), "error": str(exc)}
    print(f"phev-marl train: sweep job {entry['job']} rejected (invalid config, nothing run): {exc}", file=sys.stderr)
    _rejected_in_process.append(entry)
    path = Path(hydra_cfg.sweep.dir) / REJECTED_FILE
    try:
        old = json.loads(path.read_text()) if path.is_file() else []
    except (OSError, ValueError):
        old = []
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, json.dumps([*old, entry], indent=1).encode())


def _remove_if_empty(path: Path) -> None:
    try:
        if path.is_dir() and not any(path.iterdir()):
            path.rmdir()
    except OSError:
        pass


def _check_hydra_dirs(argv: list[str]) -> None:
    """``hydra.run.dir`` / ``hydra.sweep.dir`` given on the command line: a folder this process can
    write in, or one it can create (Hydra makes it before the task runs, so an unusable one is refused
    here, before Hydra; nothing is created)."""
    for arg in argv:
        key, sep, value = arg.partition("=")
        key = key.lstrip("+")
        if sep and key in ("hydra.run.dir", "hydra.sweep.dir") and value and "${" not in value:
            check_output(value, key, folder=True, create=False)


def train_main(argv: list[str]) -> int:
    """Run ``phev-marl train`` with Hydra overrides; return the exit code.

    Args:
        argv: Hydra command-line arguments (``key=value`` overrides, ``-m``, ``--cfg job`` ...).

    Returns:
        0 on success, 2 for a rejected config (the message names the key), Hydra's code otherwise.
    """
    try:
        _check_hydra_dirs(argv)
        check_override_types(TrainConfig, argv)  # before Hydra converts them
    except ConfigError as exc:
        print(f"phev-marl train: invalid config: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    except ValueError as exc:
        print(f"phev-marl train: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    register_configs()
    register_help_resolver()  # the key descriptions of `phev-marl train --help` (conf/config.yaml, hydra.help)
    main = hydra.main(version_base="1.3", config_path=conf_search_path(), config_name="config")(_task)
    saved = sys.argv
    sys.argv = ["phev-marl train", *argv]
    _rejected_in_process.clear()
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    try:
        main()
    except SystemExit as exc:
        code = exc.code
        if code is None:
            return 0
        return code if isinstance(code, int) else 1
    finally:
        sys.argv = saved
        _restore_root_logger(handlers, level)
    if _rejected_in_process:
        print(f"phev-marl train: {len(_rejected_in_process)} sweep job(s) rejected, see {REJECTED_FILE} in the sweep dir",
              file=sys.stderr)
        return EXIT_BAD_CONFIG
    return 0


# -- evaluate ------------------------------------------------------------------------------------

def _parse_kv(argv: list[str]) -> dict[str, str]:
    return parse_overrides(argv, keys("evaluate"), "run_dir=outputs/... cycle=wltc initial_soc=0.28")


def evaluate_main(argv: list[str]) -> int:
    """Run ``phev-marl evaluate run_dir=DIR [cycle=wltc[,udds]] [initial_soc=0.28] [agent=mg1] [policy=best|last]
    [out=FILE] [allow_unfinished=false]``.

    The run directory (finished, unless ``allow_unfinished=true``) and the folder of ``out`` (created) are
    checked before the evaluation runs.

    Loads the run's deterministic policy (the best-validated one unless ``policy=last``), drives each cycle through ``phev_marl.sim.simulate`` and
    prints the summary table (``out=`` also writes it as JSON).

    Returns:
        0 on success, 2 for a bad argument or run dir (the message names it).
    """
    try:
        args = _parse_kv(argv)
        if "run_dir" not in args:
            raise ValueError("run_dir is required: phev-marl evaluate run_dir=outputs/<run> cycle=wltc")
        cycles = [c for c in args.get("cycle", default("evaluate", "cycle")).split(",") if c]
        initial_soc = as_float("initial_soc", args["initial_soc"]) if "initial_soc" in args else None
        from phev_marl.train.policy import evaluate_run  # heavy: torch

        unfinished = args.get("allow_unfinished", default("evaluate", "allow_unfinished"))
        check_run_dir(args["run_dir"], allow_unfinished=as_bool("allow_unfinished", unfinished))
        if "out" in args:
            check_output(args["out"], "out", protected=run_files(args["run_dir"]))
        for c in cycles:
            try:
                check_cycle_name("cycle", c)
            except ConfigError as exc:
                raise ValueError(str(exc)) from None
        results = evaluate_run(args["run_dir"], cycles, initial_soc=initial_soc, agent=args.get("agent"),
                               policy=args.get("policy", default("evaluate", "policy")), vehicle=args.get("vehicle"))
    except ValueError as exc:
        print(f"phev-marl evaluate: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    from phev_marl.train.logging import summary_table  # heavy: torch (with the rest of train.logging)

    print(summary_table({"learned": results}))
    if "out" in args:
        try:
            atomic_write_bytes(args["out"], json.dumps(results, indent=2).encode())
        except OSError as exc:
            print(f"phev-marl evaluate: {os_error_line(exc)}", file=sys.stderr)
            return EXIT_BAD_CONFIG
    return 0


if __name__ == "__main__":  # pragma: no cover - the console script's path: signals as `phev-marl train`
    from phev_marl.cli import main

    sys.exit(main(["train", *sys.argv[1:]]))
