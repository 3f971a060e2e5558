#!/usr/bin/env bash
# Regenerate the reference bags of this directory (bags/README.md, bags/reference.yaml).
#   bags/make_reference_bags.sh [--only ref_low ...]
set -eo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=/dev/null
source "$root/scripts/env.sh"   # (not under set -u: colcon's setup.bash reads unset variables)
set -u
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-59}"
exec batwing-make-reference-bags --bags-dir "$root/bags" "$@"
