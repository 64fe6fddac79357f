"""ament_python build of mems_control (colcon) and a plain pip install."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'mems_control'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['mems_sim', 'mems_sim.*', 'mems_control', 'mems_control.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    # The ROS client libraries are deliberately not listed: on a Jazzy install they come from
    # the system, in a virtual environment from requirements-ros.txt (PyPI wheels).
    # rosbags (typestore, reader) and mcap (writer) pinned: bag_writer relies on their APIs
    install_requires=['numpy', 'scipy', 'PyYAML', 'rosbags==0.11.9', 'mcap==1.6.0',
                      'matplotlib'],
    python_requires='>=3.11',
    zip_safe=True,
    maintainer='mems_control developers',
    maintainer_email='mems-control@example.org',
    description=('Observer-based robust control of MEMS over ROS 2'
                 ' (H-infinity, flatness, neurofuzzy)'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mems_plant = mems_control.ros.plant_node:main',
            'mems_estimator = mems_control.ros.estimator_node:main',
            'mems_controller = mems_control.ros.controller_node:main',
            'mems_recorder = mems_control.ros.recorder_node:main',
            'mems_fleet = mems_control.ros.fleet:main',
            'mems = mems_control.tools.cli.main:main',
        ],
    },
)
