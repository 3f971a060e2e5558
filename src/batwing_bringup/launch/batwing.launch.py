"""The batwing graph on a ROS 2 Jazzy install: ``ros2 launch batwing_bringup batwing.launch.py``.

The same nodes and the same YAML parameter files as ``batwing-run`` (share/<pkg>/config/*.yaml,
found the same way, see batwing_bringup.graph.find_params_file): driver_node (the hardware-
free rig unless ``port:=/dev/ttyACM0``), sim_node, analysis_node, recorder_node (``bag:=DIR``;
default rosbag2_<date>_<time> in the working directory) and flap_profile (the flap-command
profile of config/main_job.yaml) only with ``profile:=true``: by default nothing commands the
rig until someone publishes /batwing/flap_command (batwing-run always starts the profile).
``record:=false`` leaves the recorder out; ``use_sim:=false`` the twin; ``viewer:=true`` adds
foxglove_node and wing_tf_node (watch it live in Foxglove); ``realtime_priority:=40`` is
``batwing-run --realtime`` for the driver's serial reader and the twin's publisher thread
(SCHED_FIFO; driver_node also raises the kernel's tty workers, kworker_priority), and starts
the recorder at SCHED_FIFO 5 (``chrt -f 5``) and the other nodes at nice 10, as batwing-run does
(graph.graph_scheduling). The offline report is then
``batwing-analyze <bag>``.

Every node runs in the ``batwing`` namespace (``namespace=``, graph.NAMESPACE, the one batwing-run
sets): the nodes' relative topic names become /batwing/motor_currents, /batwing/sim/..., ...
The nodes keep the names their executables give them (no ``name=``): launch_ros turns ``name=``
into a ``__node:=`` remap, which renames every node of the process, and recorder_node has two
(its drain node would appear as a second /recorder_node). driver_node, a managed node, is the
exception: a launch_ros ``LifecycleNode`` (which needs its name; its process has one node),
started with ``autostart:=false``; the launch file emits its ``configure`` transition once the
process runs and ``activate`` when it reaches ``inactive`` (OnStateTransition), as
``ros2 lifecycle set`` would. A configure that fails (no board yet) leaves it unconfigured:
``ros2 lifecycle set /batwing/driver_node configure`` then.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState

#: lifecycle_msgs/msg/Transition ids (TRANSITION_CONFIGURE, TRANSITION_ACTIVATE)
_CONFIGURE, _ACTIVATE = 1, 3


def _is_driver(action) -> bool:
    return getattr(action, 'node_name', '').endswith('/driver_node')


def _nodes(context, *args, **kwargs):
    from batwing_bringup.graph import (JobConfig, NAMESPACE, find_params_file,
                                       graph_scheduling, realtime_priority_of)

    job = JobConfig.load(None)
    if LaunchConfiguration('viewer').perform(context).lower() in ('true', '1', 'yes'):
        job = job.with_viewer()
    port = LaunchConfiguration('port').perform(context)
    bag = LaunchConfiguration('bag').perform(context)
    record = LaunchConfiguration('record').perform(context).lower() in ('true', '1', 'yes')
    use_sim = LaunchConfiguration('use_sim').perform(context).lower() in ('true', '1', 'yes')
    profile = LaunchConfiguration('profile').perform(context).lower() in ('true', '1', 'yes')
    realtime = int(LaunchConfiguration('realtime_priority').perform(context) or 0)
    actions = []
    for spec in job.nodes:
        if spec.name == 'flap_profile' and not profile:
            continue
        if spec.name == 'recorder_node' and not record:
            continue
        if spec.name == 'sim_node' and not use_sim:
            continue
        params = []
        if spec.name == 'flap_profile':
            params.append(str(job.config_file))
            waited = ['driver_node'] + (['sim_node'] if use_sim else [])
            params.append({'wait_for_nodes': waited})
            if record:          # the first step once the recorder records: the bag has it
                params.append({'wait_for_recorder': 'recorder_node'})
        else:
            found = find_params_file(spec.package, spec.name)
            if found is not None:
                params.append(str(found))
        if spec.name == 'driver_node' and port:
            params.append({'port': port})
        if realtime_priority_of(spec.name, realtime):
            params.append({'realtime_priority': realtime_priority_of(spec.name, realtime)})
        if spec.name == 'recorder_node':
            files = [str(f) for f in (find_params_file(s.package, s.name) for s in job.nodes)
                     if f is not None] + [str(job.config_file)]
            extra = {'metadata_files': files}
            if bag:
                extra['output'] = bag
            params.append(extra)
        # the graph's other nodes as batwing-run --realtime starts them (graph_scheduling)
        fifo, nice = graph_scheduling(spec.name, realtime)
        prefix = f'chrt -f {fifo}' if fifo else f'nice -n {nice}' if nice else None
        if spec.name == 'driver_node':      # managed: the transitions below drive it
            params.append({'autostart': False})
            actions.append(LifecycleNode(package=spec.package, executable=spec.executable,
                                         name='driver_node', namespace=NAMESPACE,
                                         parameters=params, output='screen', emulate_tty=True,
                                         prefix=prefix))
            actions.append(EmitEvent(event=ChangeState(lifecycle_node_matcher=_is_driver,
                                                       transition_id=_CONFIGURE)))
            continue
        actions.append(Node(package=spec.package, executable=spec.executable,
                            namespace=NAMESPACE, parameters=params, output='screen',
                            emulate_tty=True, prefix=prefix))
    return actions


def generate_launch_description():
    from batwing_bringup.graph import REALTIME_PRIORITY
    return LaunchDescription([
        DeclareLaunchArgument('port', default_value='',
                              description='serial device of the board; empty: hardware-free '
                                          'rig'),
        DeclareLaunchArgument('bag', default_value='',
                              description='bag directory to record into'),
        DeclareLaunchArgument('record', default_value='true', description='run recorder_node'),
        DeclareLaunchArgument('use_sim', default_value='true', description='run sim_node'),
        DeclareLaunchArgument('profile', default_value='false',
                              description='run flap_profile (the flap-command profile of '
                                          'config/main_job.yaml); false: the rig stays still '
                                          'until commanded'),
        DeclareLaunchArgument('realtime_priority', default_value='0',
                              description='real-time mode: SCHED_FIFO priority of the driver\'s '
                                          'reader, the twin\'s publisher thread 10 below '
                                          f'(0: off; --realtime: {REALTIME_PRIORITY})'),
        DeclareLaunchArgument('viewer', default_value='false',
                              description='run foxglove_node (Foxglove WebSocket, '
                                          'config/foxglove.yaml) and wing_tf_node (/tf)'),
        OpaqueFunction(function=_nodes),
        # driver_node (the graph's one lifecycle node) configured by the event above: activate
        RegisterEventHandler(OnStateTransition(
            goal_state='inactive',
            entities=[EmitEvent(event=ChangeState(lifecycle_node_matcher=_is_driver,
                                                  transition_id=_ACTIVATE))])),
    ])
