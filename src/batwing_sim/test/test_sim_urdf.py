"""The installed URDF: joint names match the JointState names, geometry matches Table I, and its
forward kinematics (batwing_sim.urdf_kinematics, what wing_tf_node publishes on /tf) puts the hand
tip where the model does."""

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from batwing_sim import _generated as gen
from batwing_sim import outputs as ov
from batwing_sim.model import JOINT_NAMES
from batwing_sim.params import load_params
from batwing_sim.urdf_kinematics import (axis_angle_matrix, quaternion_xyzw, rpy_matrix,
                                         UrdfError, UrdfTree)

URDF = os.path.join(os.path.dirname(__file__), '..', 'urdf', 'batwing_wing.urdf')


def _parse():
    root = ET.parse(URDF).getroot()
    assert root.tag == 'robot'
    links = {lk.get('name'): lk for lk in root.findall('link')}
    joints = {j.get('name'): j for j in root.findall('joint')}
    return links, joints


def test_joint_names_and_chain():
    links, joints = _parse()
    movable = [n for n, j in joints.items() if j.get('type') != 'fixed']
    assert movable == list(JOINT_NAMES)
    for j in joints.values():
        assert j.find('parent').get('link') in links
        assert j.find('child').get('link') in links
    axes = {n: j.find('axis').get('xyz') for n, j in joints.items() if j.find('axis') is not None}
    assert axes == {'shoulder': '1 0 0', 'arm': '0 0 1', 'elbow': '0 0 1', 'wrist': '0 0 1'}


@pytest.mark.parametrize('seed', range(5))
def test_urdf_tip_matches_model_tip(seed):
    p = load_params()
    tree = UrdfTree(open(URDF).read())
    assert tree.root == 'batwing_base' and tree.moving_joints == list(JOINT_NAMES)
    qq = np.random.default_rng(seed).uniform(-1.5, 1.5, 4)
    tip = np.array(gen.outputs(*qq, 0, 0, 0, 0, 0.0, p.vector())[ov.TIP])
    pose = tree.link_pose('hand_tip', dict(zip(JOINT_NAMES, qq)))
    np.testing.assert_allclose(pose[:3, 3], tip, atol=1e-12)
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)


def _quat_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize('seed', range(20))
def test_rotations_quaternions_round_trip(seed):
    rng = np.random.default_rng(seed)
    rpy = tuple(rng.uniform(-np.pi, np.pi, 3))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rot = rpy_matrix(rpy) @ axis_angle_matrix(axis, rng.uniform(-np.pi, np.pi))
    q = quaternion_xyzw(rot)
    assert np.linalg.norm(q) == pytest.approx(1.0) and q[3] >= 0.0
    np.testing.assert_allclose(_quat_matrix(q), rot, atol=1e-12)
    # rpy is fixed-axis roll about x, then pitch about y, then yaw about z
    r, pch, y = rpy
    np.testing.assert_allclose(
        rpy_matrix(rpy), axis_angle_matrix(np.array([0, 0, 1.0]), y)
        @ axis_angle_matrix(np.array([0, 1.0, 0]), pch)
        @ axis_angle_matrix(np.array([1.0, 0, 0]), r), atol=1e-12)


@pytest.mark.parametrize('text, match', [
    ('<robot', 'not XML'),
    ('<model/>', 'expected <robot>'),
    ('<robot><link name="a"/><link name="b"/></robot>', 'one root link'),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="ball"><parent link="a"/>'
     '<child link="b"/></joint></robot>', 'type'),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/><axis xyz="0 0 2"/></joint></robot>', 'unit vector'),
])
def test_bad_urdf_is_named(text, match):
    with pytest.raises(UrdfError, match=match):
        UrdfTree(text)


def test_urdf_masses_and_inertias_are_table1():
    p = load_params()
    links, _ = _parse()
    for name, m, I in (('arm', p.m_a_kg, p.I_a_kg_m2), ('forearm', p.m_f_kg, p.I_f_kg_m2),
                       ('hand', p.m_h_kg, p.I_h_kg_m2)):
        inertial = links[name].find('inertial')
        assert float(inertial.find('mass').get('value')) == pytest.approx(m)
        it = inertial.find('inertia')
        assert [float(it.get(k)) for k in ('ixx', 'iyy', 'izz')] == pytest.approx(list(I))
