"""The graph's names, one home: each topic and service as the nodes create it, and the namespace.

The nodes name their topics and services relatively (the constants below: ``motor_currents``,
``sim/joint_states``, ``stop``) and run in :data:`NAMESPACE`, which the launch file and
batwing-run set (``namespace=NAMESPACE``, ``--ros-args`` :data:`NAMESPACE_ARGS`): the full
names are ``/batwing/motor_currents``, ``/batwing/sim/joint_states``, ``/batwing/stop``, ... and
:func:`full` gives them to whoever reads a graph or a bag from outside (bag readers, tests,
benchmarks). ``/diagnostics``, ``/tf``, ``/tf_static`` and ``/clock`` are absolute in the nodes
and stay global. Another name for one topic is a remap (``-r motor_currents:=/elsewhere``), not
a parameter. ROS-free and import-free (tests/batwing_testing.py keeps a copy of NAMESPACE that
tests/test_bringup_launch.py checks against this one).
"""

from __future__ import annotations

NAMESPACE = '/batwing'
"""The namespace of every batwing node."""
NAMESPACE_ARGS = ('-r', f'__ns:={NAMESPACE}')
"""The ``--ros-args`` that put a node started as a process into :data:`NAMESPACE`."""

# ---- driver_node (the rig) ----------------------------------------------------------------
MOTOR_CURRENTS = 'motor_currents'            # batwing_msgs/MotorCurrents, source "rig"
RIG_STATUS = 'rig_status'                    # batwing_msgs/RigStatus
FLAP_COMMAND = 'flap_command'                # batwing_msgs/FlapCommand (driver, sim, profile)
STOP = 'stop'                                # std_srvs/Trigger service
ARM = 'arm'                                  # std_srvs/Trigger service

# ---- sim_node (the twin) ------------------------------------------------------------------
SIM_JOINT_STATES = 'sim/joint_states'        # sensor_msgs/JointState
SIM_AERO_WRENCH = 'sim/aero_wrench'          # geometry_msgs/WrenchStamped
SIM_TIP = 'sim/tip'                          # geometry_msgs/PointStamped
SIM_MOTOR_CURRENTS = 'sim/motor_currents'    # batwing_msgs/MotorCurrents, source "twin"
SIM_WING_STATE = 'sim/wing_state'            # batwing_msgs/WingState

# ---- analysis_node ------------------------------------------------------------------------
ANALYSIS_LOWPASS_RIG = 'analysis/lowpass/rig'     # batwing_msgs/MotorCurrents, filtered
ANALYSIS_LOWPASS_TWIN = 'analysis/lowpass/twin'
ANALYSIS_RETURN_MAP = 'analysis/return_map'       # batwing_msgs/ReturnMap
ANALYSIS_COMPARISON = 'analysis/comparison'       # batwing_msgs/CycleComparison

# ---- absolute (global) names --------------------------------------------------------------
DIAGNOSTICS = '/diagnostics'
TF = '/tf'
TF_STATIC = '/tf_static'
CLOCK = '/clock'

#: the current streams by source, as the nodes name them
CURRENTS = {'rig': MOTOR_CURRENTS, 'twin': SIM_MOTOR_CURRENTS}
#: analysis_node's low-pass copies of them, by source
LOWPASS = {'rig': ANALYSIS_LOWPASS_RIG, 'twin': ANALYSIS_LOWPASS_TWIN}

#: every relative name above (topics and services)
RELATIVE = (MOTOR_CURRENTS, RIG_STATUS, FLAP_COMMAND, STOP, ARM, SIM_JOINT_STATES,
            SIM_AERO_WRENCH, SIM_TIP, SIM_MOTOR_CURRENTS, SIM_WING_STATE, ANALYSIS_LOWPASS_RIG,
            ANALYSIS_LOWPASS_TWIN, ANALYSIS_RETURN_MAP, ANALYSIS_COMPARISON)
#: every absolute name above
ABSOLUTE = (DIAGNOSTICS, TF, TF_STATIC, CLOCK)


def full(name: str, namespace: str = NAMESPACE) -> str:
    """The full name of a node's ``name`` in ``namespace`` (an absolute name stays as it is):
    ``full(MOTOR_CURRENTS) == '/batwing/motor_currents'``; ``full('driver_node')`` is the
    node's full name. A name with an empty segment or a bad namespace raises ValueError."""
    if name.startswith('/'):
        return name
    if not name or '//' in name or name.endswith('/'):
        raise ValueError(f'not a relative ROS name: {name!r}')
    if not namespace.startswith('/'):
        raise ValueError(f'namespace {namespace!r} must be absolute (start with /)')
    return f'{namespace.rstrip("/")}/{name}'


def relative(name: str, namespace: str = NAMESPACE) -> str:
    """The relative name of a full one in ``namespace`` (``'/batwing/sim/tip'`` ->
    ``'sim/tip'``); a name outside the namespace raises ValueError."""
    prefix = namespace.rstrip('/') + '/'
    if not name.startswith(prefix):
        raise ValueError(f'{name!r} is not in the namespace {namespace!r}')
    return name[len(prefix):]


__all__ = ['ABSOLUTE', 'ANALYSIS_COMPARISON', 'ANALYSIS_LOWPASS_RIG', 'ANALYSIS_LOWPASS_TWIN',
           'ANALYSIS_RETURN_MAP', 'ARM', 'CLOCK', 'CURRENTS', 'DIAGNOSTICS', 'FLAP_COMMAND',
           'LOWPASS', 'MOTOR_CURRENTS', 'NAMESPACE', 'NAMESPACE_ARGS', 'RELATIVE', 'RIG_STATUS',
           'SIM_AERO_WRENCH', 'SIM_JOINT_STATES', 'SIM_MOTOR_CURRENTS', 'SIM_TIP',
           'SIM_WING_STATE', 'STOP', 'TF', 'TF_STATIC', 'full', 'relative']
