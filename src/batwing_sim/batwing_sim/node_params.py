"""sim_node's parameters (typed, ranged, described: batwing_common.params), apart from the node
so that the wiring stays short; config/sim.yaml sets them."""

from __future__ import annotations

import math

from batwing_common import flap_rules, limits
from batwing_common.params import ParamSpec
from batwing_common.topics import FLAP_COMMAND, MOTOR_CURRENTS, full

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
    ParamSpec('max_ramp_rate_hz_per_s', flap_rules.DEFAULT_MAX_RAMP_RATE_HZ_PER_S,
              'flap commands changing frequency faster than this are refused [Hz/s] (default: '
              'driver_node\'s; the twin checks commands by the driver\'s rules, '
              'batwing_common.flap_rules)', 0.01, 1000.0),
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
    ParamSpec('drive', 'measured', 'what drives the shoulder: "measured", the rig\'s crank '
              f'({full(MOTOR_CURRENTS)} flap_phase_rad: one twin sample per rig sample, same '
              'stamp and seq; falls back to "command" while the rig reports no crank for '
              'phase_timeout_s) or "command", the twin\'s own flap schedule of '
              f'{full(FLAP_COMMAND)} at publish_rate_hz (a board without an encoder; planning)',
              choices=('measured', 'command')),
    ParamSpec('phase_timeout_s', 0.5, 'measured drive: no rig crank angle for this long (no '
              'sample, or NaN phases) falls back to the command schedule, one WARN; the '
              'first rig crank angle returns to measured [s]', 0.01, 60.0),
    ParamSpec('end_stops', False, 'the built wing\'s mechanical end stops on the fold q2 '
              '(batwing_sim.crank.EndStops) in the twin too; off: the paper\'s model, which '
              'has none, and a wing that leaves the fold range is flagged and restarted '
              '(MODEL.md, The model\'s valid domain)'),
    ParamSpec('rig_wait_s', 5.0, 'measured drive at start-up: how long the twin waits for '
              'a rig (a publisher of motor_currents) before its flap schedule starts; once a '
              'rig publisher is there, the twin waits for its first sample [s]', 0.0, 600.0),
    ParamSpec('bridge_max_s', 0.1, 'measured drive: a gap between rig samples up to this long '
              'is bridged by the crank fit, a longer one restarts the wing from rest [s] '
              '(batwing_sim.crank)', 0.001, 10.0),
    ParamSpec('crank_window', 8, 'measured drive: previous rig crank angles in the causal '
              'fit of the crank rate and acceleration (batwing_sim.crank.CrankEstimator)', 1, 64),
    ParamSpec('crank_window_s', 0.02, 'measured drive: the fit uses angles no older than '
              'this [s]', 0.001, 1.0),
    ParamSpec('orbit_follow', True, 'measured drive: where the model has two settled orbits '
              'at the rig\'s settled frequency, move the twin to the one whose currents match '
              'the rig\'s (batwing_sim.orbit_follow: the search in a background thread, '
              'moves in /diagnostics orbit_*; MODEL.md, Following the rig\'s orbit)'),
    ParamSpec('rig_phase_offset_rad', 0.0, 'added to the rig\'s reported crank angle (an '
              'encoder zero elsewhere than the twin\'s phase 0) [rad]', -math.pi, math.pi),
    ParamSpec('timing_trace_path', '', 'measured drive: write each twin sample\'s timing '
              '(arrival, taken, out, CPU) to this .npy file when the node stops; empty: none '
              '(batwing_sim.timing_trace; python -m batwing_sim.timing_trace FILE summarizes)'),
)
