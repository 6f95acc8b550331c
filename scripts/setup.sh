#!/usr/bin/env bash
# Creates (or updates) the project's virtual environment in .venv with the pinned stack.
# Idempotent: a stamp keyed on the install inputs makes a second run a no-op (~0 s).
# `--readers` also makes .venv-readers (scripts/setup-readers.sh: LeRobot, robomimic and zarr 2 for
# the export tests, apart because their pins conflict with ours); scripts/test.sh passes it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV="${SEIL_VENV:-.venv}"
PY="${SEIL_PYTHON:-python3.11}"
readers() { if [ "${1:-}" = "--readers" ]; then bash scripts/setup-readers.sh; fi; }
key=$(cat pyproject.toml constraints.txt scripts/setup.sh | sha256sum | cut -c1-16)
stamp="$VENV/.seil-setup-$key"
if [ -f "$stamp" ]; then
  readers "$@"
  exit 0
fi

# Headless rendering for MuJoCo (EGL on Mesa's software rasteriser, OSMesa as fallback).
# chromium + chromium-driver: the headless browser test of the served Prefect UI (tests/test_ui.py).
apt_pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6 libglib2.0-0 chromium chromium-driver)
missing=()
for p in "${apt_pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "[setup] installing system packages: ${missing[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "[setup] missing system packages: ${missing[*]} (run: sudo apt-get install ${missing[*]})" >&2
    exit 1
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
pip=("$VENV/bin/python" -m pip install -q --disable-pip-version-check)
# This machine's pip config lists local wheel folders; pip warns once per package about the ones
# that don't exist. Those warnings are noise here.
quiet() { "$@" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2); }
# torch first, pinned: anything that pulls torch later finds it satisfied instead of fetching CUDA.
echo "[setup] installing torch (CPU)"
quiet "${pip[@]}" -c constraints.txt "torch==2.13.0"
echo "[setup] installing seil and its dependencies"
quiet "${pip[@]}" -c constraints.txt -e ".[dev]"
# robosuite/LIBERO require opencv-python (Qt build); reinstalling the headless build last leaves
# the cv2/ files from the build that needs no display libraries. See constraints.txt.
quiet "${pip[@]}" -c constraints.txt --no-deps --force-reinstall "opencv-python-headless==4.11.0.86"
"$VENV/bin/python" -m pip check
rm -f "$VENV"/.seil-setup-*
touch "$stamp"
echo "[setup] done: $VENV"
readers "$@"
