"""Forward kinematics of a URDF's joint tree (numpy, no ROS): what robot_state_publisher does.

The wing's URDF (``urdf/batwing_wing.urdf``) and the model (MODEL.md) are two descriptions of
one kinematics; ``test_urdf_kinematics.py`` holds them together (the hand tip of the URDF's
chain at the twin's joint angles is the twin's tip). URDF conventions: a joint's ``origin``
(xyz, then rpy as R = Rz(yaw) Ry(pitch) Rx(roll)) places its frame in the parent link's, then
a revolute or continuous joint rotates about ``axis`` by q, a prismatic one translates along it,
a fixed one does neither.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping
import xml.etree.ElementTree as ET

import numpy as np

MOVING = ('revolute', 'continuous', 'prismatic')
KNOWN = MOVING + ('fixed',)


class UrdfError(ValueError):
    """A URDF that cannot be read as a tree of joints (names the element and the problem)."""


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]


def _floats(text: str | None, default: tuple[float, float, float], what: str
            ) -> tuple[float, float, float]:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise UrdfError(f'{what}: {text!r} is not three numbers') from None
    if len(values) != 3:
        raise UrdfError(f'{what}: {text!r} is not three numbers')
    return values  # type: ignore[return-value]


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation about the unit vector ``axis`` by ``angle`` [rad]."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def quaternion_xyzw(rot: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation matrix, w >= 0."""
    m = rot
    t = np.trace(m)
    if t > 0.0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    q = np.array(q, dtype=float)
    q /= np.linalg.norm(q)
    if q[3] < 0.0:
        q = -q
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


class UrdfTree:
    """The joints of a URDF, parent before child, and their transforms at given positions."""

    def __init__(self, text: str) -> None:
        try:
            root = ET.fromstring(text)
        except ET.ParseError as exc:
            raise UrdfError(f'not XML: {exc}') from None
        if root.tag != 'robot':
            raise UrdfError(f'root element is <{root.tag}>, expected <robot>')
        self.name = root.get('name', '')
        links = [el.get('name') for el in root.findall('link')]
        joints: list[UrdfJoint] = []
        for el in root.findall('joint'):
            name, kind = el.get('name'), el.get('type')
            parent, child = el.find('parent'), el.find('child')
            if not name or kind not in KNOWN or parent is None or child is None:
                raise UrdfError(f'joint {name!r}: needs a name, a type in {list(KNOWN)}, '
                                f'a parent and a child (type {kind!r})')
            origin = el.find('origin')
            axis_el = el.find('axis')
            axis = _floats(None if axis_el is None else axis_el.get('xyz'), (1.0, 0.0, 0.0),
                           f'joint {name} axis')
            if kind in MOVING and not np.isclose(np.linalg.norm(axis), 1.0):
                raise UrdfError(f'joint {name}: axis {axis} is not a unit vector')
            joints.append(UrdfJoint(
                name, kind, parent.get('link', ''), child.get('link', ''),
                _floats(None if origin is None else origin.get('xyz'), (0.0, 0.0, 0.0),
                        f'joint {name} origin xyz'),
                _floats(None if origin is None else origin.get('rpy'), (0.0, 0.0, 0.0),
                        f'joint {name} origin rpy'), axis))
        children = {j.child for j in joints}
        roots = [link for link in links if link not in children]
        if len(roots) != 1:
            raise UrdfError(f'expected one root link, found {roots}')
        self.root = roots[0]
        self.joints = self._ordered(joints)
        self._by_child = {j.child: j for j in self.joints}

    def _ordered(self, joints: list[UrdfJoint]) -> list[UrdfJoint]:
        ordered, known = [], {self.root}
        pending = list(joints)
        while pending:
            ready = [j for j in pending if j.parent in known]
            if not ready:
                raise UrdfError(f'joints not connected to {self.root}: '
                                f'{[j.name for j in pending]}')
            for j in ready:
                ordered.append(j)
                known.add(j.child)
                pending.remove(j)
        return ordered

    @property
    def moving_joints(self) -> list[str]:
        return [j.name for j in self.joints if j.type in MOVING]

    @staticmethod
    def joint_transform(joint: UrdfJoint, q: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): the child frame in the parent frame at joint position ``q``."""
        rot = rpy_matrix(joint.rpy)
        t = np.array(joint.xyz, dtype=float)
        axis = np.array(joint.axis, dtype=float)
        if joint.type in ('revolute', 'continuous'):
            rot = rot @ axis_angle_matrix(axis, q)
        elif joint.type == 'prismatic':
            t = t + rot @ (axis * q)
        return rot, t

    def link_pose(self, link: str, positions: Mapping[str, float]) -> np.ndarray:
        """The 4x4 pose of ``link`` in the root frame (missing positions: KeyError)."""
        chain = []
        while link != self.root:
            if link not in self._by_child:
                raise UrdfError(f'no link {link!r} in the tree of {self.root}')
            j = self._by_child[link]
            chain.append(j)
            link = j.parent
        pose = np.eye(4)
        for j in reversed(chain):
            rot, t = self.joint_transform(j, positions[j.name] if j.type in MOVING else 0.0)
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = rot, t
            pose = pose @ step
        return pose


@dataclass(frozen=True)
class Frame:
    """One joint's transform as /tf carries it: the child frame in the parent frame."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


def joint_frames(tree: UrdfTree, positions: Mapping[str, float] | None = None,
                 fixed: bool = False) -> list[Frame]:
    """The frames of the moving joints at ``positions`` (or, ``fixed``, of the fixed joints)."""
    frames = []
    for j in tree.joints:
        if (j.type == 'fixed') != fixed:
            continue
        rot, t = tree.joint_transform(j, 0.0 if fixed else positions[j.name])  # type: ignore
        frames.append(Frame(j.parent, j.child, (float(t[0]), float(t[1]), float(t[2])),
                            quaternion_xyzw(rot)))
    return frames
