"""wing_tf_node: /tf of the twin's wing from its joint states (robot_state_publisher's job).

robot_state_publisher is not on PyPI; this node does its part for the wing: it reads the URDF
(``robot_description_file``, default: the one installed with batwing_sim), subscribes to
``/batwing/sim/joint_states`` and publishes, stamped as each joint state, the transforms of the
moving joints on ``/tf`` (at most ``publish_rate_hz``) and those of the fixed joints once on
``/tf_static`` (transient local), so that Foxglove's 3D panel, and RViz on a Jazzy desktop, show
the wing folding. Kinematics: :mod:`batwing_sim.urdf_kinematics`, held to the model's by
test_sim_urdf.py.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from batwing_common import stamps, topics
from batwing_common.node_main import run_node
from batwing_common.worker import diagnostics_publisher
from batwing_common.params import ParameterError, ParamSpec, declare_parameters
from batwing_common.qos import SAMPLES
from batwing_sim.urdf_kinematics import Frame, joint_frames, UrdfError, UrdfTree

SPECS = (
    ParamSpec('robot_description_file', '', 'URDF of the wing ("" = batwing_sim\'s installed '
              'urdf/batwing_wing.urdf)'),
    ParamSpec('publish_rate_hz', 100.0, 'at most this many /tf messages per second (joint states '
              'in between are skipped) [Hz]', min=1.0, max=10000.0),
)

TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
TF_STATIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


def installed_urdf() -> Path:
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('batwing_sim')) / 'urdf' / 'batwing_wing.urdf'


def _transforms(frames: list[Frame], stamp: Any) -> TFMessage:
    from geometry_msgs.msg import TransformStamped
    msg = TFMessage()
    for f in frames:
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id, t.child_frame_id = f.parent, f.child
        tr, q = t.transform.translation, t.transform.rotation
        tr.x, tr.y, tr.z = f.translation
        q.x, q.y, q.z, q.w = f.rotation_xyzw
        msg.transforms.append(t)
    return msg


class WingTfNode(Node):
    """JointState in, TFMessage out, through the URDF's joint tree."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('wing_tf_node', **kwargs)
        p = declare_parameters(self, SPECS)
        path = Path(p['robot_description_file']) if p['robot_description_file'] else None
        try:
            path = path or installed_urdf()
            self._tree = UrdfTree(path.read_text(encoding='utf-8'))
        except (OSError, UrdfError, LookupError) as exc:
            raise ParameterError('robot_description_file', str(path or ''),
                                 f'a readable URDF ({exc})') from None
        self._min_interval_ns = int(1e9 / p['publish_rate_hz'])
        self._last_ns: int | None = None
        self._moving = set(self._tree.moving_joints)
        self._warned = False
        self.published = 0
        self._pub = self.create_publisher(TFMessage, topics.TF, TF_QOS)
        self._static = self.create_publisher(TFMessage, topics.TF_STATIC, TF_STATIC_QOS)
        diagnostics_publisher(self)   # an ERROR there if a callback fails (run_node)
        self._static.publish(_transforms(joint_frames(self._tree, fixed=True),
                                         self.get_clock().now().to_msg()))
        sub = self.create_subscription(JointState, topics.SIM_JOINT_STATES, self._on_joints,
                                       SAMPLES)
        self.get_logger().info(f'/tf of {self._tree.name} ({len(self._moving)} joints) from '
                               f'{sub.topic_name}, {path}')

    def _on_joints(self, msg: JointState) -> None:
        stamp_ns = stamps.stamp_ns(msg.header.stamp)
        if self._last_ns is not None and 0 <= stamp_ns - self._last_ns < self._min_interval_ns:
            return
        positions = dict(zip(msg.name, msg.position))
        missing = self._moving - positions.keys()
        if missing:
            if not self._warned:
                self._warned = True
                self.get_logger().warning(f'joint states without {sorted(missing)}: no /tf '
                                          f'(the URDF names {sorted(self._moving)})')
            return
        self._last_ns = stamp_ns
        self._pub.publish(_transforms(joint_frames(self._tree, positions), msg.header.stamp))
        self.published += 1


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: WingTfNode(), args)
