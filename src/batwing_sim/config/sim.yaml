# sim_node parameters (ROS 2 params file):
#   ros2 run batwing_sim sim_node --ros-args --params-file share/batwing_sim/config/sim.yaml
sim_node:
  ros__parameters:
    publish_rate_hz: 500.0        # [Hz] every /batwing/sim topic; = driver_node sample_rate_hz
    dt_s: 0.0025                  # [s] RK4 step (largest within 1e-6 rad over two Table I cycles)
    params_file: ''               # wing parameter YAML; '' = the installed config/table1.yaml
    joint_damping_n_m_s: 0.002    # [N m s/rad] passive-joint damping (= table1.yaml's c_v, MODEL.md); < 0 keeps the file's
    max_frequency_hz: 10.0        # [Hz] flap commands above this are refused
    frame_id: batwing_base        # frame of aero_wrench, tip, wing_state (MODEL.md)
    command_topic: /batwing/flap_command
    diagnostics_period_s: 1.0     # [s]
    publish_wing_state: true      # also /batwing/sim/wing_state (batwing_msgs/WingState)
    max_lag_s: 0.5                # [s] further behind than this, skip ahead (counted) instead of catching up
    realtime_priority: 0          # SCHED_FIFO priority of the publisher thread (0: off; batwing-run --realtime)
    max_clock_jump_s: 5.0         # [s] larger forward clock jumps restart the twin
