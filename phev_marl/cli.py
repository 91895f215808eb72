"""``phev-marl`` console script: one dispatcher, each sub-command lives with its layer.

Arguments after the sub-command are Hydra-style ``key=value`` overrides.

    phev-marl simulate cycle=udds initial_soc=0.3
    phev-marl train [overrides]          # TorchRL DDPG learners (phev_marl.train)
    phev-marl evaluate run_dir=... cycle=wltc initial_soc=0.28
    phev-marl compare methods=rule,ecms,aecms,dp cycles=udds,wltc out=DIR
    phev-marl dp cycle=wltc initial_soc=0.28
    phev-marl report sweep_dir=multirun/...
    phev-marl studies [studies=systems,...]  # the five studies' multiruns, then the report
    phev-marl export run_dir=... format=numpy|onnx|torchscript out=policy.npz
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import signal
import sys

import phev_marl

from phev_marl._cli_args import COMMAND_ARGS, help_text, keys, wants_help
from phev_marl._io import RunFileError, os_error_line
from phev_marl._signals import handle_signals, stop_requested
from phev_marl._completion import completion_request, completion_script

COMMANDS: dict[str, tuple[str, str, str]] = {
    "simulate": ("phev_marl.simulate_cli", "main", "drive a cycle with a simple controller and print the summary"),
    "train": ("phev_marl.train.cli", "train_main", "train DDPG agents (Hydra overrides)"),
    "evaluate": ("phev_marl.train.cli", "evaluate_main", "evaluate a trained run directory on a cycle"),
    "compare": ("phev_marl.evaluation.cli", "compare_main", "the comparison table (paper Table 8) with DP"),
    "dp": ("phev_marl.control.cli", "dp_main", "dynamic-programming optimum for a cycle"),
    "report": ("phev_marl.analysis.cli", "report_main", "aggregate a Hydra multirun sweep"),
    "studies": ("phev_marl.analysis.studies", "studies_main", "the paper's five studies: the multiruns and the report"),
    "export": ("phev_marl.train.export", "export_main", "write a trained policy as numpy (.npz), onnx or torchscript"),
}


def _usage() -> str:
    lines = ["usage: phev-marl <command> [key=value ...]", "       phev-marl --version", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, _, help_) in COMMANDS.items()]
    lines += ["", "phev-marl <command> --help lists a command's keys (train: Hydra's config groups and keys).",
              'Shell completion (bash, zsh): eval "$(phev-marl -sc install=bash)"']
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run ``phev-marl <command> [key=value ...]``; return the exit code.

    SIGINT (Ctrl-C) or SIGTERM at any moment, start-up included, stops the command with one line on
    stderr and exit code 130 or 143, never a traceback (:mod:`phev_marl._signals`; ``train`` first
    finishes its round of updates and writes a checkpoint, a second signal stops it at once).
    """
    command = (list(sys.argv[1:] if argv is None else argv) or [""])[0]
    where = f"phev-marl {command}" if command in COMMANDS else "phev-marl"
    with handle_signals(ignore_after_stop=True):
        try:
            code = _main(argv)
        except BrokenPipeError:  # e.g. `phev-marl compare --help | head`: the reader left; not an error
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
            return 0
        except KeyboardInterrupt as exc:  # SignalStop, or a Ctrl-C that came before the handler
            name = getattr(exc, "name", "SIGINT")
            detail = getattr(exc, "detail", "")
            print(f"{where}: {name} received; stopped at once{'; ' + detail if detail else ''}", file=sys.stderr)
            return int(getattr(exc, "exit_code", 130))
        signum = stop_requested()
        if signum is not None and code != 128 + signum:
            # The stop came where a library turned it into its own error (Hydra reports an exception
            # raised inside its config composition as a failed config, exit 1): still the signal's code.
            print(f"{where}: {signal.Signals(signum).name} received; stopped at once", file=sys.stderr)
            return 128 + signum
        return code


def version() -> str:
    """The installed distribution's version (``importlib.metadata``); the package's own
    ``__version__`` where phev-marl runs from a source tree that is not installed."""
    try:
        return importlib.metadata.version("phev-marl")
    except importlib.metadata.PackageNotFoundError:
        return phev_marl.__version__


def _main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if argv[0] in ("-V", "--version"):
        print(f"phev-marl {version()}")
        return 0
    try:
        completion = completion_request(argv)
    except ValueError as exc:
        print(f"phev-marl: {exc}", file=sys.stderr)
        return 2
    if completion is not None and completion[0] != "query":  # query: Hydra answers it (phev-marl train)
        print(completion_script(*completion, COMMANDS, {name: keys(name) for name in COMMANDS if name in COMMAND_ARGS}))
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"phev-marl: unknown command {name!r}.\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, func_name, summary = COMMANDS[name]
    if name in COMMAND_ARGS and wants_help(rest):
        print(help_text(name, summary))
        return 0
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        print(f"phev-marl {name}: missing dependency {exc.name!r}; install the extra: pip install 'phev-marl[train]'",
              file=sys.stderr)
        return 2
    try:
        result = getattr(module, func_name)(rest)
    except RunFileError as exc:  # a damaged run file or export the sub-command did not turn into a message itself
        print(f"phev-marl {name}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a disk that fills or a folder made read-only while the command runs
        if isinstance(exc, BrokenPipeError):
            raise
        print(f"phev-marl {name}: {os_error_line(exc)}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
