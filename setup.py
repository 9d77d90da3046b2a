"""ament_python package tsmc_ros: builds with colcon in a ROS 2 install and pip-installs in a venv.

Dependencies are declared here once. The ROS 2 Jazzy wheels from PyPI are the ``ros`` extra, so
a colcon build on a sourced ROS install does not try to replace the distro's rclpy.
"""
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = 'tsmc_ros'
VERSION = '0.1.0'

# name -> module:function. Every executable lands in lib/tsmc_ros (ros2 run) under colcon and in
# bin/ when pip-installed; `tsmc` is the umbrella with one subcommand per executable.
EXECUTABLES = {
    'tsmc': 'tsmc_ros.cli:main',
    'sim_driver': 'sim_driver.node:main',
    'controller': 'tsmc_ros.nodes.controller:main',
    'recorder': 'tsmc_ros.nodes.recorder:main',
    'replay': 'tsmc_ros.nodes.replay:main',
    'metrics': 'tsmc_ros.tools.metrics_cli:main',
    'recover': 'tsmc_ros.tools.recover:main',
    'experiment': 'tsmc_ros.tools.experiment:main',
    'composed': 'tsmc_ros.nodes.composed:main',
    'bench': 'tsmc_ros.tools.bench.cli:main',
    'viz': 'tsmc_ros.nodes.viz:main',
    'campaign': 'tsmc_ros.tools.campaign.cli:main',
    'tune': 'tsmc_ros.tools.tuning.tune:main',
    'verdict': 'tsmc_ros.tools.tuning.verdict:main',
}

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={'sim_driver': ['arms/*/*.urdf', 'arms/*/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml') + glob('config/*.xml'))),
        ('share/' + PACKAGE + '/config/campaigns', sorted(glob('config/campaigns/*.yaml'))),
        *[('share/' + PACKAGE + '/arms/' + Path(d).name, sorted(glob(d + '/*')))
          for d in sorted(glob('sim_driver/arms/*'))],
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.py'))),
        ('share/' + PACKAGE + '/foxglove', sorted(glob('foxglove/*.json'))),
    ],
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'numpy>=1.24',
        'scipy>=1.10',
        'numba>=0.59',                  # the batched backend's compiled kernels (campaigns)
        'PyYAML>=6',
        'pybullet>=3.2.5',
        'mcap>=1.1',
        'lz4',          # MCAP chunk codecs: tsmc_ros.io.bag decompresses chunks itself
        'zstandard',
        'matplotlib>=3.7',
        'pillow>=9',                    # arm animation GIFs (matplotlib needs it too)
        # campaigns and tuning
        'dask[distributed]>=2024.8',
        'bokeh>=3.1',                   # the Dask dashboard of `tsmc campaign --dashboard`
        'optuna>=5,<6',
        'tqdm>=4.60',
        'psutil>=5.9',                  # worker memory and sockets (distributed needs it too)
        # live view in Foxglove
        'foxglove-sdk>=0.30,<0.31',
    ],
    extras_require={
        # ROS 2 Jazzy from PyPI wheels (real rclpy + Fast DDS); skip on a sourced ROS install.
        'ros': ['ros-jazzy-rclpy[fastrtps]==7.1.6', 'ros-jazzy-common-interfaces==5.3.6'],
        'test': [
            'pytest>=7',
            'pytest-xdist>=3',          # make test: two workers (test/conftest.py splits domains)
            'rosbags>=0.10',
            'mcap-ros2-support>=0.5',
            'colcon-core',
            'colcon-ros',
            'colcon-python-setup-py',
            'colcon-bash',
            'websockets>=12',
            'lxml>=4.9',              # test_dds_profile: the Fast DDS profile against its schema
            'pin>=3',                 # test_arm_pinocchio: an independent rigid-body library
        ],
    },
    zip_safe=True,
    maintainer='tsmc_ros developers',
    maintainer_email='tsmc_ros@example.org',
    description='Neural-network terminal sliding-mode control of a current-driven manipulator.',
    license='Apache-2.0',
    entry_points={'console_scripts': [f'{k} = {v}' for k, v in EXECUTABLES.items()]},
)
