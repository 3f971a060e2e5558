# foxglove_node parameters: ros2 run batwing_bringup foxglove_node --ros-args -r __ns:=/batwing
#   --params-file $(ros2 pkg prefix batwing_bringup)/share/batwing_bringup/config/foxglove.yaml
# (/**/<node>: the section applies in any namespace; batwing_common.params_file)
/**/foxglove_node:
  ros__parameters:
    host: 127.0.0.1              # bind address; 0.0.0.0 serves every interface (lab network)
    port: 8765                   # Foxglove's default; 0 = any free port (logged)
    topic_regex: "^/batwing/.*|^/diagnostics$|^/tf(_static)?$"
    graph_scan_period_s: 0.5     # [s] look for new topics this often
    queue_depth: 1000            # messages buffered per topic in DDS
    robot_description_file: ""   # "" = batwing_sim's installed URDF; "none" = no /robot_description
    status_period_s: 1.0         # [s] /diagnostics
