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
