#!/usr/bin/env bash
# The test command (README): builds the environment if needed, lints, runs every test.
# Extra arguments go to pytest, e.g. ./test.sh -k driver -x
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/bootstrap.sh --firmware --clients
set +u
# shellcheck source=scripts/env.sh
source scripts/env.sh
set -u
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   # tests never leave this machine
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-99}"
echo "== ruff (line length 99)"
ruff check .
echo "== pytest"
# Two workers (pytest-xdist), a test file each at a time: the suite's processes leave a core
# idle about half the time, and every test must hold on a loaded machine anyway. Each worker
# takes its own slice of the test domains. BATWING_TEST_WORKERS=0 (or -n 0) runs it serially.
python -m pytest -n "${BATWING_TEST_WORKERS:-2}" --dist loadfile --durations=15 "$@"
