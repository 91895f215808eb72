# Sourced by the isolated recipes: build $VENV once (CPU torch first, then the library's own pins, then
# phev-marl's core dependencies and phev-marl itself with --no-deps).
#   make_venv "<library requirement> ..." "<phev-marl core requirement> ..."
# TORCH (default 2.13.0) and TORCH_INDEX (default the CPU wheel index; TORCH_INDEX= to use only the
# configured indexes, e.g. a local mirror with a CPU wheel) choose the torch wheel.
make_venv() {
  local libs=$1 core=$2
  local torch=${TORCH:-2.13.0}
  local index=${TORCH_INDEX-https://download.pytorch.org/whl/cpu}
  local extra=()
  [ -n "$index" ] && extra=(--extra-index-url "$index")
  if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q --upgrade pip
    "$VENV/bin/pip" install -q "torch==$torch" "${extra[@]}"
    # shellcheck disable=SC2086  # word splitting of the requirement lists is intended
    "$VENV/bin/pip" install -q "torch==$torch" $libs "${extra[@]}"
    # shellcheck disable=SC2086
    "$VENV/bin/pip" install -q $core
    "$VENV/bin/pip" install -q --no-deps -e "$ROOT"
  fi
}
