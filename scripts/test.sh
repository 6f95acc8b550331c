#!/usr/bin/env bash
# Second README command: set up (if needed, the readers' venv too) and run the whole test suite.
# Arguments go to pytest (`bash scripts/test.sh -m "not slow"`, `bash scripts/test.sh tests/test_store.py`).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
source scripts/env.sh
# Lint and format first (seconds): the tree is ruff-clean or the run fails (settings: pyproject.toml).
.venv/bin/ruff check .
.venv/bin/ruff format --check .
# The readers' venv (scripts/setup-readers.sh: 2-3.5 min on a fresh machine, mostly downloads) is made
# while the tests run; tests/test_export_readers.py waits for it (SEIL_READERS_SETUP: its log, and
# beside it the .rc file with its exit status). A no-op when it is already made.
export SEIL_READERS_SETUP="$PWD/.venv-readers.log"
rm -f "$SEIL_READERS_SETUP.rc"
( set +e; bash scripts/setup-readers.sh > "$SEIL_READERS_SETUP" 2>&1; echo $? > "$SEIL_READERS_SETUP.rc" ) &
readers=$!
set +e
# Two test processes (pytest-xdist), one per core of the CI machine: the simulator tests wait on
# process start-up, imports and servers much of the time. A module's tests stay in one process
# (--dist loadscope), so its module fixtures are made once. SEIL_TEST_PROCESSES=0: one process.
.venv/bin/python -m pytest -n "${SEIL_TEST_PROCESSES:-2}" --dist loadscope "$@"
rc=$?
wait "$readers"
set -e
# pytest exits 5 when it collected no test: that is a failure here, never a pass.
if [ $rc -eq 5 ]; then echo "no tests ran: failing" >&2; exit 1; fi
exit $rc
