"""ament_python package ftquad_msgs_py: the ftquad contract (topics, parameters, params files, bags).

Build for ``ros2 run`` with colcon (see docs/ros_users.md); ``pip install -e`` is enough for
the in-process tests and tools.
"""

from setuptools import find_packages, setup

package_name = 'ftquad_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # rclpy and the message packages come from the ros-* wheels (requirements.txt) or from a
    # ROS 2 Jazzy install; they are deliberately not listed here.
    install_requires=['numpy', 'pyyaml', 'mcap', 'mcap-ros2-support', 'zstandard', 'lz4'],
    extras_require={'test': ['pytest']},
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='ftquad developers',
    maintainer_email='ftquad@example.com',
    description='ftquad contract: topics, QoS, frames, converters, parameter schema, params files, MCAP bags.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'bag_recorder = ftquad_msgs_py.bag.recorder_node:main',
            'bag_player = ftquad_msgs_py.bag.player_node:main',
        ],
    },
)
