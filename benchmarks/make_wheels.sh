#!/usr/bin/env bash
# Fill .whl/ (ignored) with the wheels the GPU machine lacks, for benchmarks/device_check.sh.
#
#   bash benchmarks/make_wheels.sh          # here, with network; then carry .whl to the device
#
# The GPU image (Python 3.12, jax 0.11.2 + CUDA plugin, flax, optax, equinox, sympy, attrs,
# absl-py, pyyaml, h5py, numpy, scipy, matplotlib, tqdm, ...) has no jax-md / jax-cfd, nor
# these of their import-time needs (python -X importtime -c 'import vigs_jax, jax_md,
# jax_cfd' against the image's package list): e3nn-jax (jax_md imports it; the image's
# e3nn is the PyTorch one), jraph, ml_collections (jax_md), tree-math (jax_cfd). Every
# wheel is pure Python (py3-none-any), fetched --no-deps for Python 3.12, and installed
# there with --no-deps over the image's jax. Also our own wheel, and .whl/SOURCE: the
# commit and a hash of the package's sources, so device_check.sh imports the wheel only
# when it was built from the tree it runs in.
set -euo pipefail
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$REPO"
PY=${PYTHON:-python3}
WHEELS=(jax-md==0.2.29 jax-cfd==0.2.1 e3nn-jax==0.21.0 jraph==0.0.6.dev0 ml_collections==1.1.0 tree-math==0.2.1)

rm -rf .whl && mkdir -p .whl
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d .whl "${WHEELS[@]}"
left=()   # what setuptools leaves in the tree, removed unless it was there before
for d in build vigs_jax.egg-info; do [ -e "$d" ] || left+=("$d"); done
"$PY" -m pip wheel -q --no-deps . -w .whl
for d in "${left[@]}"; do rm -rf "$d"; done

hash=$(find vigs_jax pyproject.toml -type f \( -name '*.py' -o -name '*.yaml' -o -name '*.toml' \) \
  -not -path '*/__pycache__/*' | LC_ALL=C sort | xargs sha256sum | sha256sum | cut -c1-16)
commit=$(git rev-parse HEAD 2>/dev/null || echo unknown)
dirty=$(git status --porcelain --untracked-files=no 2>/dev/null | grep -q . && echo " (dirty)" || true)
printf 'commit %s%s\nsources %s\nbuilt %s\n' "$commit" "$dirty" "$hash" "$(date -Is)" > .whl/SOURCE

n=$(ls .whl/*.whl | wc -l)
size=$(du -cb .whl/*.whl | tail -1 | cut -f1)
echo "make_wheels: $n wheels, $((size / 1024)) KiB in .whl/"
ls -l .whl
if [ "$size" -gt $((32 * 1024 * 1024)) ]; then
  echo "make_wheels: .whl is over 32 MiB (a device call carries 64 MiB in all)" >&2
  exit 1
fi
