from setuptools import find_packages, setup

package_name = 'batwing_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    tests_require=['pytest'],   # colcon test runs pytest (the repository's pytest.ini)
    zip_safe=True,
    maintainer='batwing lab',
    maintainer_email='batwing@example.com',
    description='Shared node plumbing for batwing.',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
