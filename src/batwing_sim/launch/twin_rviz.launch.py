"""The twin and its URDF on a Jazzy desktop: sim_node + robot_state_publisher (+ RViz).

    ros2 launch batwing_sim twin_rviz.launch.py rviz:=true

sim_node runs in the ``batwing`` namespace (as under batwing_bringup's launch file and
batwing-run): its relative topics are /batwing/sim/...; robot_state_publisher, in the global
namespace, is remapped onto /batwing/sim/joint_states and turns it into TF for the URDF in
share/batwing_sim/urdf/batwing_wing.urdf (fixed frame: batwing_base).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from batwing_common import topics


def generate_launch_description():
    share = get_package_share_directory('batwing_sim')
    with open(os.path.join(share, 'urdf', 'batwing_wing.urdf'), encoding='utf-8') as fh:
        urdf = fh.read()
    return LaunchDescription([
        DeclareLaunchArgument('rviz', default_value='false'),
        Node(package='batwing_sim', executable='sim_node', name='sim_node', namespace='batwing',
             parameters=[os.path.join(share, 'config', 'sim.yaml')]),
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             parameters=[{'robot_description': urdf}],
             remappings=[('joint_states', topics.full(topics.SIM_JOINT_STATES))]),
        Node(package='rviz2', executable='rviz2',
             condition=IfCondition(LaunchConfiguration('rviz')),
             arguments=['-f', 'batwing_base']),
    ])
