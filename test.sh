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
# Serial by default (what CI runs). BATWING_TEST_WORKERS=2 runs it on two pytest-xdist
# workers, a test file each at a time, in about half the time (each worker takes its own slice
# of the test domains); 4 of 6 such runs had one failure under the contention (CONTRIBUTING).
python -m pytest -n "${BATWING_TEST_WORKERS:-0}" --dist loadfile --durations=15 "$@"
