"""The plain Gymnasium ids after ``import phev_marl`` (and nothing else), in fresh interpreters: with
Gymnasium imported before or after it, through ``gymnasium.make`` / ``make_vec``, and in SB3's
``SubprocVecEnv`` workers started with ``spawn`` and ``forkserver`` (each re-imports the main script,
whose ``import phev_marl`` registers the ids there)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),
        "OMP_NUM_THREADS": "1"}


def _run(tmp_path: Path, code: str, *args: str) -> str:
    script = tmp_path / "script.py"  # a file, not -c: spawned workers re-import the main script
    script.write_text(textwrap.dedent(code))
    proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, cwd=tmp_path,
                          env=_ENV, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


@pytest.mark.parametrize("order", ["phev_marl first", "gymnasium first"])
def test_plain_ids_after_import_phev_marl(tmp_path, order) -> None:
    imports = "import phev_marl\nimport gymnasium as gym" if order == "phev_marl first" else \
        "import gymnasium as gym\nimport phev_marl"
    out = _run(tmp_path, imports + """
import sys
import numpy as np
assert "phev_marl.envs" not in sys.modules  # registering imports no env code
assert "numba" not in sys.modules and "torch" not in sys.modules
assert not any(type(f).__name__ == "_AwaitGymnasium" for f in sys.meta_path)  # done: nothing left behind
spec = gym.spec("phev_marl/MultiModePHEV-Single-v0")
assert spec.entry_point == "phev_marl.envs.gym_envs:MultiModePHEVSingleEnv"
assert gym.envs.registration.__loader__ is gym.envs.registration.__spec__.loader
assert "registry" in gym.envs.registration.__loader__.get_source("gymnasium.envs.registration")
env = gym.make("phev_marl/MultiModePHEV-Joint-v0", cycle="udds")
assert env.reset(seed=0)[0].shape == (5,)  # the default observation: five features
vec = gym.make_vec("phev_marl/MultiModePHEV-Single-v0", num_envs=2, cycle="udds")
assert type(vec).__name__ == "MultiModePHEVSingleVectorEnv" and vec.reset(seed=0)[0].shape == (2, 5)
sync = gym.make_vec("phev_marl/MultiModePHEV-Single-v0", num_envs=2, vectorization_mode="sync", cycle="udds")
print(sync.reset(seed=0)[0].shape)
""")
    assert out.strip() == "(2, 5)"


@pytest.mark.parametrize("method", ["spawn", pytest.param("forkserver", marks=pytest.mark.slow)])
def test_sb3_subproc_vec_env_with_spawn_and_forkserver(tmp_path, method) -> None:
    """Each worker a fresh interpreter that finds the ids (spawn in the fast tier, forkserver too in the slow)."""
    pytest.importorskip("stable_baselines3")
    out = _run(tmp_path, """
        import sys
        import numpy as np
        import phev_marl
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import SubprocVecEnv

        if __name__ == "__main__":
            for method in sys.argv[1:]:
                venv = make_vec_env("phev_marl/MultiModePHEV-Single-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                                    env_kwargs={"cycle": "udds"}, vec_env_kwargs={"start_method": method})
                venv.reset()
                obs, *_ = venv.step(np.zeros((2, 1), np.float32))
                venv.close()
                print(method, obs.shape)
        """, method)
    assert out.splitlines() == [f"{method} (2, 5)"]
