#!/usr/bin/env bash
# Second README command: set up (if needed, the readers' venv too) and run the whole test suite.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh --readers
source scripts/env.sh
# Lint and format first (seconds): the tree is ruff-clean or the run fails (settings: pyproject.toml).
.venv/bin/ruff check .
.venv/bin/ruff format --check .
set +e
.venv/bin/python -m pytest "$@"
rc=$?
set -e
# pytest exits 5 when it collected no test: that is a failure here, never a pass.
if [ $rc -eq 5 ]; then echo "no tests ran: failing" >&2; exit 1; fi
exit $rc
