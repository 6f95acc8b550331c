#!/usr/bin/env bash
# Creates .venv-readers: LeRobot, robomimic and zarr 2 (diffusion_policy's), the real readers the
# export tests (tests/test_export_readers.py) open our exports with, apart from .venv because their
# pins conflict with ours (scripts/readers.txt says why each is there). Idempotent: a stamp keyed on
# the inputs makes a second run a no-op. About 2 minutes on a 2-core machine (README, "Export and import").
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
VENV="${SEIL_READERS_VENV:-.venv-readers}"
PY="${SEIL_PYTHON:-python3.11}"
key=$(cat scripts/readers.txt scripts/readers-deps.txt scripts/setup-readers.sh | sha256sum | cut -c1-16)
stamp="$VENV/.seil-readers-$key"
[ -f "$stamp" ] && exit 0
t0=$SECONDS

# torchcodec decodes with the system's FFmpeg shared libraries (any of FFmpeg 4-7): libavdevice
# depends on all the others it loads. Debian names them by soname version, so take the one on offer.
if ! ldconfig -p | grep -q 'libavdevice\.so\.'; then
  if [ "$(id -u)" = 0 ]; then
    apt-cache search --names-only '^libavdevice[0-9]+$' | grep -q . || apt-get update -qq
    pkg=$(apt-cache search --names-only '^libavdevice[0-9]+$' | cut -d' ' -f1 | sort -V | tail -1)
    echo "[setup-readers] installing $pkg (FFmpeg libraries for torchcodec)"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$pkg" >/dev/null
  else
    echo "[setup-readers] missing FFmpeg's libavdevice (run: sudo apt-get install libavdevice59 or the like)" >&2
    exit 1
  fi
fi

rm -rf "$VENV"
echo "[setup-readers] creating $VENV with $PY"
"$PY" -m venv "$VENV"
pip=("$VENV/bin/python" -m pip install -q --disable-pip-version-check)
quiet() { "$@" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2); }
# torch first, as in setup.sh: the CPU build; nothing after it may replace it with a CUDA one.
quiet "${pip[@]}" "torch==2.13.0"
quiet "${pip[@]}" -c scripts/readers-deps.txt -r scripts/readers-deps.txt
quiet "${pip[@]}" --no-deps -r scripts/readers.txt
touch "$stamp"
echo "[setup-readers] done: $VENV in $((SECONDS - t0)) s"
