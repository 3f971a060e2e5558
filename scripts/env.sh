# Source this file (bash): the batwing venv, the ROS 2 environment, the built workspace overlay,
# and DDS kept on this machine unless you chose otherwise.
#   source scripts/env.sh            # after scripts/bootstrap.sh
# With --no-overlay the workspace's install/ is not sourced (used by bootstrap.sh itself).
_bw_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_bw_venv="$_bw_root/.venv"

if [ "${ROS_DISTRO:-}" = "jazzy" ] && [ -d /opt/ros/jazzy ]; then
  : # /opt/ros/jazzy already sourced by the user
else
  export AMENT_PREFIX_PATH="$_bw_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$_bw_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export ROS_DISTRO=jazzy
  export ROS_VERSION=2
  export ROS_PYTHON_VERSION=3
  export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
  # what the ROS wheels' bootstrapper would set before re-executing the interpreter: set it once
  # here so that no Python process re-executes itself (and sys.argv / pids stay as started)
  _bw_libs="$_bw_venv/lib"
  for _d in "$_bw_venv"/lib/python3.*/site-packages/ros_*.libs; do
    [ -d "$_d" ] && _bw_libs="$_bw_libs:$_d"
  done
  export LD_LIBRARY_PATH="$_bw_libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
  unset _d _bw_libs
fi
export VIRTUAL_ENV="$_bw_venv"
export PATH="$_bw_venv/bin:$PATH"

if [ "${1:-}" != "--no-overlay" ] && [ -f "$_bw_root/install/setup.bash" ]; then
  # shellcheck source=/dev/null
  source "$_bw_root/install/setup.bash"
  # the packages' console scripts (batwing-analyze, batwing-run, ...) on PATH, as `ros2 run` would
  for _d in "$_bw_root"/install/batwing_*/lib/batwing_*; do
    [ -d "$_d" ] && PATH="$_d:$PATH"
  done
  export PATH
  unset _d
fi

# Keep DDS on this machine unless the user chose a range (SUBNET to spread over a lab network).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# batwing's Fast DDS profile (nodes that start together see each other within a second, not at
# the 3 s periodic announcement; the file says why), unless you set one of your own; batwing-run
# does the same for its nodes where this file was not sourced
case "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}" in
  rmw_fastrtps*)
    if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] \
        && [ -f "$_bw_root/src/batwing_bringup/config/fastdds.xml" ]; then
      export FASTRTPS_DEFAULT_PROFILES_FILE="$_bw_root/src/batwing_bringup/config/fastdds.xml"
    fi ;;
esac
export BATWING_ROOT="$_bw_root"
unset _bw_root _bw_venv
