# sim_node parameters (ROS 2 params file):
#   ros2 run batwing_sim sim_node --ros-args -r __ns:=/batwing \
#       --params-file share/batwing_sim/config/sim.yaml
# (/**/<node>: the section applies in any namespace; batwing_common.params_file)
/**/sim_node:
  ros__parameters:
    publish_rate_hz: 500.0        # [Hz] every /batwing/sim topic; = driver_node sample_rate_hz
    dt_s: 0.0025                  # [s] RK4 step (largest within 1e-6 rad over two Table I cycles); at most the step stable up to max_frequency_hz (MODEL.md, Step size)
    params_file: ''               # wing parameter YAML; '' = the installed config/table1.yaml
    joint_damping_n_m_s: 0.002    # [N m s/rad] passive-joint damping (= table1.yaml's c_v, MODEL.md); < 0 keeps the file's
    max_frequency_hz: 6.0         # [Hz] flap commands above this are refused (= the rig firmware's limit)
    max_ramp_rate_hz_per_s: 10.0  # [Hz/s] flap commands changing frequency faster are refused (= driver.yaml's)
    frame_id: batwing_base        # frame of aero_wrench, tip, wing_state (MODEL.md)
    diagnostics_period_s: 1.0     # [s]
    publish_wing_state: true      # also /batwing/sim/wing_state (batwing_msgs/WingState)
    max_lag_s: 0.5                # [s] further behind than this, skip ahead (counted) instead of catching up
    compute_lead_s: 0.002         # [s] each sample computed up to this long ahead (at most one period), published at its time
    realtime_priority: 0          # SCHED_FIFO priority of the publisher thread (0: off; batwing-run --realtime)
    max_clock_jump_s: 5.0         # [s] larger forward clock jumps restart the twin
    lag_warn_s: 0.1               # [s] a sample this far behind its time, or a skipped one: /diagnostics WARN
    lag_error_after_s: 5.0        # [s] behind that long: ERROR
    drive: measured               # measured: the rig's crank drives the shoulder (one twin sample per rig sample, same stamp); command: the flap schedule
    phase_timeout_s: 0.5          # [s] measured: no rig crank angle this long -> the command schedule (one WARN) until it returns
    end_stops: false              # the built wing's end stops in the twin too (the paper's model has none: MODEL.md)
    orbit_follow: true            # measured: move the twin to the settled orbit whose currents match the rig's (MODEL.md)
    rig_wait_s: 5.0               # [s] measured, at start-up: wait this long for a rig publisher before the schedule starts
    bridge_max_s: 0.1             # [s] measured: rig gaps up to this long are bridged, longer ones restart the wing from rest
    crank_window: 8               # measured: previous crank angles in the causal rate/acceleration fit
    crank_window_s: 0.02          # [s] measured: no older than this
    rig_phase_offset_rad: 0.0     # [rad] added to the rig's crank angle (an encoder zero elsewhere than the twin's)
    timing_trace_path: ''         # measured: each twin sample's timing to this .npy at the stop (batwing_sim.timing_trace)
