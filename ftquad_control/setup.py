"""ament_python package ftquad_control: paths, path-following laws, controller node and tools.

Build for ``ros2 run`` with colcon (see docs/ros_users.md); ``pip install -e`` is enough for
the in-process tests and tools.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = 'ftquad_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config is a committed relative symlink to the repository's top-level config/.
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    # rclpy and the message packages come from the ros-* wheels (requirements.txt) or from a
    # ROS 2 Jazzy install; they are deliberately not listed here, and neither are the sibling
    # packages ftquad_sim and ftquad_msgs_py (pip would look for them on PyPI).
    install_requires=[
        'numpy', 'sympy', 'matplotlib',
    ],
    extras_require={'test': ['pytest']},
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='ftquad developers',
    maintainer_email='ftquad@example.com',
    description='ftquad control: paths, nominal and three-rotor path-following laws, controller node, '
                'scenario runner, sweeps and analysis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'path_follower = ftquad_control.nodes.path_follower_node:main',
            'markers = ftquad_control.nodes.markers_node:main',
            'ftquad_nodes = ftquad_control.nodes.composed:main',
            'ftquad_headless = ftquad_control.tools.headless_cli:main',
            'ftquad_run = ftquad_control.tools.scenario_runner:main',
            'ftquad_sweep = ftquad_control.tools.sweep_cli:main',
            'ftquad_analyze = ftquad_control.tools.analyze_cli:main',
        ],
    },
)
