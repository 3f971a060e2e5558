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
# ROS_DOMAIN_ID: yours if exported; else batwing-run takes one per user of the machine
# ((42 + uid) % 102, printed in its first line) and refuses a domain with another batwing graph.
exec batwing-run "$@"
