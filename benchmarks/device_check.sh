#!/usr/bin/env bash
# One prepared device check (issue 18, item 1): every GPU figure in one JSON + log under $OUT.
#
#   OUT=DIR bash benchmarks/device_check.sh [device_check.py options]        # on the GPU machine
#   JAX_PLATFORMS=cpu OUT=DIR bash benchmarks/device_check.sh                  # tiny dry run (CPU)
#
# Writes $OUT/device_check.json (replaced after every part) and $OUT/device_check.log.
# Where jax-md is missing (the GPU image has jax, not jax-md / jax-cfd) and .whl/ exists
# (filled here by benchmarks/make_wheels.sh), the wheels are installed with --no-deps into
# /tmp/site over the image's jax. vigs_jax is imported from its wheel when the wheel was built
# from this tree's sources (.whl/SOURCE), else from the tree itself. Total deadline:
# DEVICE_CHECK_DEADLINE_S (480 s by default), counted from this script's start.
set -u
export DEVICE_CHECK_T0=$(date +%s.%N)
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO"
OUT=${OUT:-$REPO/device_check_out}
mkdir -p "$OUT"
PY=${PYTHON:-python3}
export PYTHONUNBUFFERED=1

src_hash() {  # the package's sources, as make_wheels.sh hashes them
  (cd "$REPO" && find vigs_jax pyproject.toml -type f \( -name '*.py' -o -name '*.yaml' -o -name '*.toml' \) \
     -not -path '*/__pycache__/*' | LC_ALL=C sort | xargs sha256sum | sha256sum | cut -c1-16)
}

{
  echo "[device_check.sh] $(date -Is) repo $REPO, out $OUT"
  use_tree=1
  if [ -d .whl ] && ! "$PY" -c 'import jax_md' 2>/dev/null; then
    echo "[device_check.sh] jax_md missing: installing $(ls .whl/*.whl | wc -l) wheels from .whl into /tmp/site"
    if "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site .whl/*.whl; then
      export PYTHONPATH=/tmp/site${PYTHONPATH:+:$PYTHONPATH}
      if [ -f .whl/SOURCE ] && grep -q "sources $(src_hash)" .whl/SOURCE; then
        use_tree=0
        echo "[device_check.sh] vigs_jax from its wheel ($(head -1 .whl/SOURCE))"
      else
        echo "[device_check.sh] the vigs_jax wheel was not built from these sources: vigs_jax from the tree"
      fi
    else
      echo "[device_check.sh] wheel install failed; going on (the parts will say what is missing)"
    fi
  fi
  if [ "$use_tree" = 1 ]; then
    export PYTHONPATH=$REPO${PYTHONPATH:+:$PYTHONPATH}
  fi
  "$PY" benchmarks/device_check.py --out "$OUT" "$@"
} 2>&1 | tee "$OUT/device_check.log"
exit "${PIPESTATUS[0]}"
