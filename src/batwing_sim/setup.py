import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'batwing_sim'


#: not installed from the share trees: caches, editor and git files (dot files: share_tree)
SKIP = ('__pycache__',)


def share_tree(*dirs):
    """data_files entries installing each directory tree under share/<package>/, less SKIP and
    dot files (one text in every batwing setup.py: tests/test_one_source_names.py)."""
    entries = []
    for top in dirs:
        for root, subdirs, files in os.walk(top):
            subdirs[:] = [d for d in subdirs if d not in SKIP and not d.startswith('.')]
            paths = [os.path.join(root, f) for f in files if not f.startswith('.')]
            if paths:
                entries.append((os.path.join('share', package_name, root), paths))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'': ['*.yaml', '*.json', '*.txt', '*.h', '*.hpp', '*.cpp', '*.ino']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml'] + glob('*.md')),
    ] + share_tree('config', 'launch', 'urdf'),
    install_requires=['setuptools'],
    tests_require=['pytest'],   # colcon test runs pytest (the repository's pytest.ini)
    zip_safe=False,
    maintainer='batwing lab',
    maintainer_email='batwing@example.com',
    description='The batwing digital twin: 4-DOF bat-wing model of the seed paper, and sim_node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = batwing_sim.node:main',
            'wing_tf_node = batwing_sim.tf_node:main',
            'batwing-sim-report = batwing_sim.report:main',
            'batwing-sim-sweep = batwing_sim.sweep:main',
            'batwing-sim-efficiency = batwing_sim.efficiency:main',
            'batwing-explore = batwing_sim.explore:main',
            'batwing-sim-orbits = batwing_sim.orbit_map:main',
        ],
    },
)
