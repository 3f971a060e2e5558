"""sim_node's parameters (typed, ranged, described: batwing_common.params), apart from the node
so that the wiring stays short; config/sim.yaml sets them."""

from __future__ import annotations

import math

from batwing_common import limits
from batwing_common.params import ParamSpec

from batwing_sim import monitor
from batwing_sim.twin import DEFAULT_DT_S

SPECS = (
    ParamSpec('publish_rate_hz', float(limits.DEFAULT_SAMPLE_RATE_HZ),
              'sample rate of every /batwing/sim topic [Hz] (default: the driver sample rate)',
              *map(float, limits.SAMPLE_RATE_RANGE_HZ)),
    ParamSpec('dt_s', DEFAULT_DT_S,
              'RK4 step of the physics [s], independent of the publish rate (default: the '
              'largest within 1e-6 rad of a fine reference over two Table I cycles); at most '
              'the step stable up to max_frequency_hz (MODEL.md, Step size)', 1e-6, 0.05),
    ParamSpec('params_file', '', 'wing parameter YAML (empty: the installed Table I)'),
    ParamSpec('joint_damping_n_m_s', 0.002,
              'viscous damping of the passive joints [N m s/rad] (Table I prints 0.0, read as '
              '2e-3: MODEL.md); negative: keep the parameter file value; tunable (the twin '
              'carries on from its state)', -1.0, 10.0, read_only=False),
    ParamSpec('max_frequency_hz', limits.MAX_FREQUENCY_HZ, 'flap commands above this are refused '
              '[Hz] (default: the rig firmware\'s limit, so the twin refuses what the rig does)',
              0.1, 100.0),
    ParamSpec('frame_id', 'batwing_base', 'frame of the wrench, tip and wing state'),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics [s]', 0.05, 60.0),
    ParamSpec('publish_wing_state', True, 'also publish /batwing/sim/wing_state'),
    ParamSpec('max_lag_s', 0.5, 'further behind than this, skip ahead instead of catching up '
              '[s]', 0.001, 60.0),
    ParamSpec('compute_lead_s', 2e-3, 'each sample is computed up to this long before its '
              'time and published at it (system time; with use_sim_time at its time), so that '
              'it goes out at its time, not one physics step later [s]; at most one period: '
              'the next sample is computed once the last is out (at 500 Hz and 1 kHz the '
              'default means right away: one wake-up per sample); a flap command arriving in '
              'the lead acts from the next sample computed; 0: computed at its time', 0.0, 0.01),
    ParamSpec('realtime_priority', 0, 'SCHED_FIFO priority of the publisher thread, memory '
              'locked, short GIL switch interval (batwing_common.realtime; 0: off; needs '
              'CAP_SYS_NICE or an rtprio limit)', 0, 99),
    ParamSpec('max_clock_jump_s', 5.0,
              'a forward clock jump larger than this restarts the twin instead of '
              'integrating through it [s]', 0.01, 3600.0),
    ParamSpec('lag_warn_s', monitor.WARN_LAG_S, 'a sample this far behind its time, or a '
              'skipped one, raises /diagnostics WARN [s]', 0.001, 60.0),
    ParamSpec('lag_error_after_s', monitor.ERROR_AFTER_S, 'behind for this long: ERROR [s]',
              0.0, 3600.0),
    ParamSpec('follow_rig_phase', True, 'steer the schedule onto the rig\'s crank phase '
              '(/batwing/motor_currents flap_phase_rad) when it reports one (phase_follow.py)'),
    ParamSpec('phase_follow_tau_s', 0.5, 'time constant of that steering [s]', 0.01, 60.0),
    ParamSpec('rig_phase_offset_rad', 0.0, 'added to the rig\'s reported phase (an encoder '
              'zero elsewhere than the twin\'s phase 0) [rad]', -math.pi, math.pi),
)
