#!/usr/bin/env bash
# RLlib multi-agent PPO on multimode_phev_v0 (one policy per agent), in a venv of its own: RLlib pins its own
# gymnasium (1.2.2 for ray 2.60). CPU torch first; phev-marl with --no-deps plus its core deps.
#
#   examples/isolated/rllib.sh [iterations]     (default 3 training iterations; VENV=... to reuse a venv)
#
# Expected output (the last line; docs/integrations.md records a run):
#   rllib ppo: 1 iterations, 2256.0 env steps, 2.0 episodes; mean episode return mg1 -1839.2 mg2 -10700.0
#   (with argument 1, recorded in docs/integrations.md)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
VENV=${VENV:-$ROOT/.venv-rllib}
ITERS=${1:-3}
# shellcheck source=examples/isolated/_venv.sh
source "$ROOT/examples/isolated/_venv.sh"
make_venv 'ray[rllib]==2.60.0' 'numba>=0.59,<0.70 pettingzoo>=1.24 matplotlib>=3.7'
"$VENV/bin/python" -c "import ray, gymnasium, torch; print('ray', ray.__version__, 'gymnasium', gymnasium.__version__, 'torch', torch.__version__)"
"$VENV/bin/python" "$ROOT/examples/isolated/rllib_run.py" --iterations "$ITERS"
