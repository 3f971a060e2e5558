"""batwing's Fast DDS profile (src/batwing_bringup/config/fastdds.xml) is one Fast DDS loads:
a node started with it reports no XML error, and the same node with a broken copy does (so
the check can fail). Every process test runs with the profile (test.sh sources
scripts/env.sh); how much sooner nodes see each other is measured in bench/discovery.py."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from batwing_testing import ROOT, new_domain_id, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PROFILE = ROOT / 'src' / 'batwing_bringup' / 'config' / 'fastdds.xml'
NODE = ('import rclpy\nrclpy.init()\nn = rclpy.create_node("profile_probe")\n'
        'print("node up", flush=True)\nn.destroy_node()\nrclpy.shutdown()\n')


def _node_with(profile) -> subprocess.CompletedProcess:
    env = ros_env(new_domain_id(), {'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile),
                                    'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'})
    return subprocess.run([sys.executable, '-c', NODE], env=env, capture_output=True,
                          text=True, timeout=60)


def test_fast_dds_loads_the_profile_without_an_error(tmp_path):
    assert os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE') == str(PROFILE)   # env.sh set it
    good = _node_with(PROFILE)
    said = good.stdout + good.stderr           # Fast DDS logs its XML errors on stdout
    assert good.returncode == 0 and 'node up' in good.stdout, said
    assert 'XMLPARSER' not in said and 'Error' not in said, said
    broken = tmp_path / 'broken.xml'
    broken.write_text(PROFILE.read_text().replace('</count>', '</cnt>'))
    bad = _node_with(broken)
    said = re.sub(r'\x1b\[[0-9;]*m', '', bad.stdout + bad.stderr)     # its colours off
    assert 'XMLPARSER Error' in said and 'broken.xml' in said, said
