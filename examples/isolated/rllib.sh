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
TORCH=${TORCH:-2.13.0}
# The CPU wheels (TORCH_INDEX= to use only the configured indexes, e.g. a local mirror with a CPU wheel)
TORCH_INDEX=${TORCH_INDEX-https://download.pytorch.org/whl/cpu}
EXTRA=()
[ -n "$TORCH_INDEX" ] && EXTRA=(--extra-index-url "$TORCH_INDEX")
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --upgrade pip
  "$VENV/bin/pip" install -q "torch==$TORCH" "${EXTRA[@]}"
  "$VENV/bin/pip" install -q "torch==$TORCH" "ray[rllib]==2.60.0" "${EXTRA[@]}"
  "$VENV/bin/pip" install -q "numba>=0.59,<0.70" "pettingzoo>=1.24" "matplotlib>=3.7"
  "$VENV/bin/pip" install -q --no-deps -e "$ROOT"
fi
"$VENV/bin/python" -c "import ray, gymnasium, torch; print('ray', ray.__version__, 'gymnasium', gymnasium.__version__, 'torch', torch.__version__)"
"$VENV/bin/python" "$ROOT/examples/isolated/rllib_run.py" --iterations "$ITERS"
