"""The overrides that make the tests' trainings take seconds (imported by the test modules).

A run's validation drives every case of ``trainer.validation_cycles`` x ``trainer.validation_socs`` x
``trainer.validation_ref_shifts`` (84 cases of the 1128-s learning cycle by default) before and after
training; a test of the training path, the run dir, the CLI or the signals needs one case. The tests of
the validation itself set their cases explicitly.
"""

from __future__ import annotations

ONE_VALIDATION_CASE: dict[str, list] = {
    "trainer.validation_cycles": ["learning_fixed"],
    "trainer.validation_socs": [0.28],
    "trainer.validation_ref_shifts": [0.0],
}
"""Validation on one case: the fixed-order learning cycle from SoC 0.28 at the env's own target."""

ONE_CASE: list[str] = [f"{k}=[{','.join(str(v) for v in vs)}]" for k, vs in ONE_VALIDATION_CASE.items()]
"""The same as ``phev-marl train`` overrides."""

SMOKE: list[str] = ["trainer=smoke", "logger=none", "env.num_envs=4", "trainer.frames_per_batch=40", *ONE_CASE]
"""``phev-marl train`` overrides: the smoke trainer's schedule (3 episodes of 100 s) on 4 vehicles,
validating on one case, no logger."""
