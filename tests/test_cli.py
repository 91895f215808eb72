"""The ``phev-marl`` dispatcher and the ``simulate`` sub-command."""

from __future__ import annotations

from phev_marl.cli import main


def test_usage_and_unknown_command(capsys):
    assert main([]) == 0
    assert "simulate" in capsys.readouterr().out
    assert main(["fly"]) == 2
    assert "unknown command 'fly'" in capsys.readouterr().err


def test_simulate_prints_an_audited_summary(capsys):
    assert main(["simulate", "cycle=udds", "initial_soc=0.3"]) == 0
    out = capsys.readouterr().out
    assert "fuel (SoC-corrected)" in out and "shortfall steps" in out and "energy residual" in out


def test_simulate_rejects_bad_arguments(capsys):
    assert main(["simulate", "cycle=udds", "speed=3"]) == 2
    assert "unknown key 'speed'" in capsys.readouterr().err
    assert main(["simulate", "initial_soc=0.99"]) == 2
    assert "outside the SoC window" in capsys.readouterr().err
    assert main(["simulate", "cycle=nope"]) == 2
    assert "Shipped cycles" in capsys.readouterr().err
    assert main(["simulate", "initial_soc=abc"]) == 2  # the one number reader of every sub-command
    assert "initial_soc must be a number, got 'abc'." in capsys.readouterr().err


def test_version_prints_the_installed_version(capsys):
    import importlib.metadata

    import phev_marl

    assert main(["--version"]) == 0
    out = capsys.readouterr().out.strip()
    assert out == f"phev-marl {importlib.metadata.version('phev-marl')}"
    assert out == f"phev-marl {phev_marl.__version__}"  # the installed metadata and the package agree
    assert main(["-V"]) == 0 and capsys.readouterr().out.strip() == out


def test_shell_completion_requests_are_checked(capsys):
    assert main(["train", "-sc", "install=fish"]) == 2
    assert "bash and zsh, not 'fish'" in capsys.readouterr().err
    assert main(["-sc", "install"]) == 2
    assert "expects install=SHELL" in capsys.readouterr().err
    assert main(["-sc", "install=zsh"]) == 0
    assert capsys.readouterr().out.startswith("autoload -Uz bashcompinit && bashcompinit\n")
    assert main(["train", "-sc", "uninstall=bash"]) == 0
    assert "complete -r phev-marl" in capsys.readouterr().out


def test_shell_completion_installs_and_completes_in_bash(tmp_path):
    """``eval "$(phev-marl train -sc install=bash)"`` in bash, then the completion function called as
    bash calls it on <TAB>: command names, Hydra's groups and keys after ``train`` (asked from
    ``phev-marl train -sc query=bash``), the keys of another command."""
    import os
    import shutil
    import stat
    import subprocess
    import sys
    from pathlib import Path

    if shutil.which("bash") is None:
        import pytest

        pytest.skip("no bash")
    root = Path(__file__).resolve().parents[1]
    bindir = tmp_path / "bin"
    bindir.mkdir()
    exe = bindir / "phev-marl"  # this checkout's dispatcher under the console script's name
    exe.write_text(f'#!/bin/sh\nexec {sys.executable} -m phev_marl.cli "$@"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    script = r'''
eval "$(phev-marl train -sc install=bash)" || exit 3
complete -p phev-marl
comp() {
    COMP_LINE="$1"; COMP_POINT=${#COMP_LINE}; read -ra COMP_WORDS <<< "$COMP_LINE"
    [[ "$COMP_LINE" == *" " ]] && COMP_WORDS+=("")
    COMP_CWORD=$(( ${#COMP_WORDS[@]} - 1 )); COMPREPLY=()
    _phev_marl_completion; echo "$1|${COMPREPLY[*]}"
}
comp "phev-marl tr"
comp "phev-marl train agent="
comp "phev-marl train agent=maddpg trainer.epi"
comp "phev-marl compare me"
'''
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}",
           "PYTHONPATH": os.pathsep.join([str(root), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "complete -o default -o nospace -F _phev_marl_completion phev-marl"
    replies = dict(line.split("|", 1) for line in lines[1:])
    assert replies["phev-marl tr"] == "train"
    assert replies["phev-marl train agent="].split() == ["agent=iddpg", "agent=joint", "agent=maddpg", "agent=single"]
    assert replies["phev-marl train agent=maddpg trainer.epi"] == "trainer.episodes="
    assert replies["phev-marl compare me"] == "methods="


def test_train_help_describes_every_key(capsys):
    """``phev-marl train --help`` lists each key with its value in the composed config (overrides
    applied) and the comment of its schema field."""
    from phev_marl.train.config import default_config
    from phev_marl.train.config_help import descriptions

    assert main(["train", "agent=maddpg", "--help"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "== Keys ==" in lines and "agent: iddpg, joint, maddpg, single" in lines
    i = lines.index("agent.critic=centralised")  # the override's value
    assert lines[i + 1].strip() == "multi only: independent (IDDPG, the paper) | centralised (MADDPG)"
    assert lines[lines.index("agent.gamma=0.99") + 1].strip() == "discount factor per 1 s step"
    assert lines[lines.index("trainer.eval_cycles=[udds,wltc]") + 1].strip().startswith("test cycles")
    assert not any("no description" in line for line in lines)
    assert 'Shell completion (bash, zsh): eval "$(phev-marl -sc install=bash)"' in lines
    # every key of the default config is described
    from omegaconf import OmegaConf

    flat = []

    def walk(node, prefix):
        for k, v in node.items():
            (walk(v, f"{prefix}{k}.") if isinstance(v, dict) else flat.append(prefix + k))

    walk(OmegaConf.to_container(default_config()), "")
    assert sorted(set(flat) - set(descriptions())) == []
