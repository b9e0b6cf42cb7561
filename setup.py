"""ament_python package: `colcon build` installs nodes to lib/maisac_ros, config and launch to share."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'maisac_ros'

# ROS 2 nodes: `ros2 run maisac_ros <name>` finds these in lib/maisac_ros.
NODES = [
    'bs_tx',
    'channel',
    'eve_detector',
    'bs_sensing',
    'ue_rx',
    'optimizer',
    'monitor',
    'recorder',
    'player',
    'rerun_viz',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['tests', 'tests.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml') + glob('config/*.xml'))),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='maisac_ros maintainers',
    maintainer_email='maintainers@maisac-ros.org',
    description='Privacy-aware FD monostatic MA-ISAC emulator (core + ROS 2 nodes).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['maisac = maisac_ros.commands.main:main']
        + [f'{name} = maisac_ros.nodes.{name}:main' for name in NODES],
    },
)
