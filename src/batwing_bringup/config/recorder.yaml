# recorder_node parameters (ROS params-file format); batwing-run sets output and metadata_files.
/**/recorder_node:
  ros__parameters:
    storage: mcap                    # mcap | sqlite3
    compression: zstd                # MCAP chunk compression: none | zstd | lz4
    topics: ['']                     # [''] = every topic matching topic_regex
    topic_regex: '^/batwing/.*|^/diagnostics$'
    exclude_regex: ''
    max_bag_size_bytes: 0            # [B] 0 = one file
    max_bag_duration_s: 0.0          # [s] 0 = one file
    flush_interval_s: 0.5            # [s] at most this much is lost on SIGKILL
    reorder_window_s: 0.1            # [s] files in receive-time order: messages wait this long
    drain_period_s: 0.02             # [s] take the queued messages this often (longer: less CPU; within queue_depth)
    graph_scan_period_s: 0.5         # [s]
    queue_depth: 2000
    metadata_nodes: [driver_node, sim_node, analysis_node, flap_profile]   # in the recorder's namespace
    metadata_timeout_s: 5.0          # [s] a parameter request unanswered this long is asked again
    status_period_s: 1.0             # [s]
