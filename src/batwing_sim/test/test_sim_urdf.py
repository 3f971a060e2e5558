"""The installed URDF: joint names match the JointState names, geometry matches Table I."""

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from batwing_sim import _generated as gen
from batwing_sim.model import JOINT_NAMES
from batwing_sim.params import load_params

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


def _fk(joints, qq):
    """Forward kinematics of the URDF chain to hand_tip (origins are pure translations)."""
    def rot(axis, a):
        c, s = np.cos(a), np.sin(a)
        if axis == '1 0 0':
            return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    R, p = np.eye(3), np.zeros(3)
    order = ['shoulder', 'arm', 'elbow', 'wrist', 'hand_tip']
    for i, name in enumerate(order):
        j = joints[name]
        p = p + R @ np.array([float(v) for v in j.find('origin').get('xyz').split()])
        if j.get('type') != 'fixed':
            R = R @ rot(j.find('axis').get('xyz'), qq[i])
    return p


@pytest.mark.parametrize('seed', range(3))
def test_urdf_tip_matches_model_tip(seed):
    p = load_params()
    _, joints = _parse()
    qq = np.random.default_rng(seed).uniform(-1, 1, 4)
    tip = np.array(gen.outputs(*qq, 0, 0, 0, 0, 0.0, p.vector())[8:11])
    np.testing.assert_allclose(_fk(joints, qq), tip, atol=1e-12)


def test_urdf_masses_and_inertias_are_table1():
    p = load_params()
    links, _ = _parse()
    for name, m, I in (('arm', p.m_a_kg, p.I_a_kg_m2), ('forearm', p.m_f_kg, p.I_f_kg_m2),
                       ('hand', p.m_h_kg, p.I_h_kg_m2)):
        inertial = links[name].find('inertial')
        assert float(inertial.find('mass').get('value')) == pytest.approx(m)
        it = inertial.find('inertia')
        assert [float(it.get(k)) for k in ('ixx', 'iyy', 'izz')] == pytest.approx(list(I))
