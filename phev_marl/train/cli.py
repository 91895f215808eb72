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
import sys
from pathlib import Path
from typing import Any

__all__ = ["conf_search_path", "evaluate_main", "train_main", "EXIT_BAD_CONFIG"]

EXIT_BAD_CONFIG = 2
"""Exit code of a rejected config or argument."""


def conf_search_path() -> str:
    """Where Hydra finds ``config.yaml``: ``<repo>/conf`` beside the imported ``phev_marl`` (a source
    checkout: its own tree, even where an editable install of another checkout maps
    ``phev_marl.hydra_conf`` elsewhere), else the installed ``phev_marl.hydra_conf``."""
    import importlib.util

    source = Path(__file__).resolve().parents[2] / "conf"
    if (source / "config.yaml").is_file() and (source.parent / "phev_marl").is_dir():
        return str(source)
    try:
        spec = importlib.util.find_spec("phev_marl.hydra_conf")
    except ModuleNotFoundError:
        spec = None
    if spec is not None and spec.submodule_search_locations:
        return "pkg://phev_marl.hydra_conf"
    return str(Path(__file__).resolve().parents[2] / "conf")


class _Exit(SystemExit):
    """Raised inside the Hydra task to leave with a clean message and exit code."""


def _task(cfg: Any) -> None:
    """The Hydra task: validate, then train in Hydra's output dir."""
    from hydra.core.hydra_config import HydraConfig

    from phev_marl.train.config import ConfigError, validate

    from hydra.types import RunMode

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    # In a multirun a rejected job must fail alone (an exception), not end the sweep (SystemExit).
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        validate(cfg)
    except ConfigError as exc:
        print(f"phev-marl train: invalid config: {exc}", file=sys.stderr)
        _remove_if_empty(run_dir)
        if multirun:
            raise
        raise _Exit(EXIT_BAD_CONFIG) from None

    from phev_marl.train.trainer import Trainer, TrainerError

    try:
        trainer = Trainer(cfg, run_dir, hydra_cfg=HydraConfig.get())
    except (ConfigError, TrainerError) as exc:
        print(f"phev-marl train: {exc}", file=sys.stderr)
        _remove_if_empty(run_dir)
        if multirun:
            raise
        raise _Exit(EXIT_BAD_CONFIG) from None
    result = trainer.train()
    print(result.table())
    if cfg.trainer.compare_baselines:
        print(result.baseline_table())
    print(f"run dir: {run_dir}")


def _remove_if_empty(path: Path) -> None:
    try:
        if path.is_dir() and not any(path.iterdir()):
            path.rmdir()
    except OSError:
        pass


def train_main(argv: list[str]) -> int:
    """Run ``phev-marl train`` with Hydra overrides; return the exit code.

    Args:
        argv: Hydra command-line arguments (``key=value`` overrides, ``-m``, ``--cfg job`` ...).

    Returns:
        0 on success, 2 for a rejected config (the message names the key), Hydra's code otherwise.
    """
    import hydra

    from phev_marl.train.config import register_configs

    register_configs()
    main = hydra.main(version_base="1.3", config_path=conf_search_path(), config_name="config")(_task)
    saved = sys.argv
    sys.argv = ["phev-marl train", *argv]
    try:
        main()
    except SystemExit as exc:
        code = exc.code
        if code is None:
            return 0
        return code if isinstance(code, int) else 1
    finally:
        sys.argv = saved
    return 0


# -- evaluate ------------------------------------------------------------------------------------

_EVAL_KEYS = ("run_dir", "cycle", "initial_soc", "agent", "policy", "out")


def _parse_kv(argv: list[str]) -> dict[str, str]:
    from phev_marl._cli_args import parse_overrides

    return parse_overrides(argv, _EVAL_KEYS, "run_dir=outputs/... cycle=wltc initial_soc=0.28")


def evaluate_main(argv: list[str]) -> int:
    """Run ``phev-marl evaluate run_dir=DIR [cycle=wltc[,udds]] [initial_soc=0.28] [agent=mg1] [policy=best|last]
    [out=FILE]``.

    Loads the run's deterministic policy (the best-validated one unless ``policy=last``), drives each cycle through ``phev_marl.sim.simulate`` and
    prints the summary table (``out=`` also writes it as JSON).

    Returns:
        0 on success, 2 for a bad argument or run dir (the message names it).
    """
    try:
        args = _parse_kv(argv)
        if "run_dir" not in args:
            raise ValueError("run_dir is required: phev-marl evaluate run_dir=outputs/<run> cycle=wltc")
        cycles = [c for c in args.get("cycle", "wltc").split(",") if c]
        initial_soc: float | None = None
        if "initial_soc" in args:
            try:
                initial_soc = float(args["initial_soc"])
            except ValueError:
                raise ValueError(f"initial_soc must be a number, got {args['initial_soc']!r}.") from None
        from phev_marl.train.config import ConfigError, _known_cycle
        from phev_marl.train.policy import evaluate_run

        for c in cycles:
            try:
                _known_cycle("cycle", c)
            except ConfigError as exc:
                raise ValueError(str(exc)) from None
        results = evaluate_run(args["run_dir"], cycles, initial_soc=initial_soc, agent=args.get("agent"),
                               policy=args.get("policy", "best"))
    except ValueError as exc:
        print(f"phev-marl evaluate: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    from phev_marl.train.logging import summary_table

    print(summary_table({"learned": results}))
    if "out" in args:
        Path(args["out"]).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(train_main(sys.argv[1:]))
