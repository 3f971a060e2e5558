#!/usr/bin/env bash
# The main job (README): the whole graph on the hardware-free rig (or a board: --port DEV),
# recorded to a bag, analysed into a report folder. ./run.sh --help lists the options.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/bootstrap.sh --quiet
set +u
# shellcheck source=scripts/env.sh
source scripts/env.sh
set -u
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
exec batwing-run "$@"
