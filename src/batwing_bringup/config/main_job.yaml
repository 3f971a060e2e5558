# The main job's flap-command profile (ROS params-file format): batwing-run starts flap_profile
# with this file, and launch/batwing.launch.py does the same. A ramp through three flapping
# frequencies (gearbox output shaft): low, middle (the paper's 2.5 Hz, omega = 5 pi rad/s), high.
/**/flap_profile:
  ros__parameters:
    t_s: [0.0, 5.0, 10.0]            # [s] from the profile start (once driver and twin listen)
    frequency_hz: [1.5, 2.5, 3.5]    # [Hz]
    ramp_s: [1.0, 1.0, 1.0]          # [s] linear ramp to each frequency
    stop_after_s: 0.0                # [s] 0: keep flapping until the job stops
    stop_ramp_s: 1.0                 # [s]
    max_frequency_hz: 6.0            # [Hz] refuse a profile above this (= the rig firmware's limit)
    wait_for_nodes: [driver_node, sim_node]  # start once both listen to /batwing/flap_command
    wait_for_rig_link: true          # and the rig's link is up (driver rejects commands before)
    wait_for_rig: true               # and the driver publishes the rig's samples (active)
    wait_for_twin: true              # and the twin publishes (it follows the rig's samples)
    wait_for_recorder: ''            # and this recorder records (batwing-run and the launch
                                     # file set recorder_node when they record)
    wait_timeout_s: 20.0             # [s]
    resend_period_s: 1.0             # [s]
    period_s: 0.02                   # [s]

# batwing-run itself (read by batwing-run; valid ROS params-file syntax so that the file still
# loads with --params-file: the section is for a node called batwing_run, which has none)
batwing_run:
  ros__parameters:
    duration_s: 15.0                 # [s] default run length from the first flap command
                                     # (the graph ready), --duration overrides
    startup_timeout_s: 120.0         # [s] give up if the graph is not ready by then
    stop_timeout_s: 10.0             # [s] SIGINT -> wait this long -> SIGKILL
    progress_period_s: 1.0           # [s]
    domain_probe_s: 4.0              # [s] listen this long for another batwing graph on the
                                     # job's ROS domain before starting (refuse if one is there;
                                     # > Fast DDS's 3 s announcement period: graph.DOMAIN_WATCH_S)
    link_timeout_s: 60.0             # [s] stop with a PROBLEM if the rig link is not up by then
    nodes:                           # package/executable, started in this order
      - batwing_bringup/recorder_node
      - batwing_driver/driver_node
      - batwing_sim/sim_node
      - batwing_analysis/analysis_node
      - batwing_bringup/flap_profile
    viewer_nodes:                    # added by --viewer (launch file: viewer:=true)
      - batwing_sim/wing_tf_node     # /tf of the twin's wing (robot_state_publisher's job)
      - batwing_bringup/foxglove_node  # Foxglove WebSocket server (config/foxglove.yaml)
