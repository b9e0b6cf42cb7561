"""ament_python package: `colcon build` installs nodes to lib/maisac_ros, config and launch to share."""

import os
import sys
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'maisac_ros'

# ROS 2 nodes: `ros2 run maisac_ros <name>` finds these in lib/maisac_ros. The graph is described
# once, in maisac_ros/graph/description.py (pure Python: importable before the package is installed).
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from maisac_ros.graph.description import console_scripts  # noqa: E402

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['tests', 'tests.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml') + glob('config/*.xml'))),
        ('share/' + PACKAGE + '/config/foxglove', glob('config/foxglove/*.json')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='maisac_ros maintainers',
    maintainer_email='maintainers@maisac-ros.org',
    description='Privacy-aware FD monostatic MA-ISAC emulator (core + ROS 2 nodes).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['maisac = maisac_ros.commands.main:main', *console_scripts()],
    },
)
