#!/usr/bin/env bash
# BenchMARL IDDPG and MADDPG on multimode_phev_v0, in a venv of its own: BenchMARL 1.5.2 pins TorchRL 0.11,
# older than phev-marl's (0.15). CPU torch goes in first (a plain `pip install benchmarl` pulls a CUDA torch,
# about 5.5 GB); phev-marl goes in with --no-deps (its `train` extra asks for TorchRL 0.15) plus its core deps.
#
#   examples/isolated/benchmarl.sh [frames]      (default 6000 frames per algorithm; VENV=... to reuse a venv)
#
# Expected output (the last lines; docs/integrations.md records a run):
#   benchmarl iddpg: 2000 frames, 2 iterations; mean return of the episodes collected in the last iteration -6079.6
#   benchmarl maddpg: 2000 frames, 2 iterations; mean return of the episodes collected in the last iteration -5974.1
#   (with argument 2000, recorded in docs/integrations.md)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
VENV=${VENV:-$ROOT/.venv-benchmarl}
FRAMES=${1:-6000}
# shellcheck source=examples/isolated/_venv.sh
source "$ROOT/examples/isolated/_venv.sh"
make_venv 'benchmarl==1.5.2 torchrl==0.11.* tensordict==0.11.*' 'numba>=0.59,<0.70 gymnasium>=1.0 pettingzoo>=1.24 matplotlib>=3.7'
"$VENV/bin/python" -c "import benchmarl, torchrl, torch; print('benchmarl', benchmarl.__version__ if hasattr(benchmarl, '__version__') else '?', 'torchrl', torchrl.__version__, 'torch', torch.__version__)"
for algo in iddpg maddpg; do
  "$VENV/bin/python" "$ROOT/examples/isolated/benchmarl_run.py" --algo "$algo" --frames "$FRAMES"
done
