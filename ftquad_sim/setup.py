"""ament_python package ftquad_sim: the simulated world and the plant_simulator and fault_manager nodes.

Build for ``ros2 run`` with colcon (see docs/ros_users.md); ``pip install -e`` is enough for
the in-process tests and tools.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = 'ftquad_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config is a committed relative symlink to the repository's top-level config/.
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
    ],
    # rclpy and the message packages come from the ros-* wheels (requirements.txt) or from a
    # ROS 2 Jazzy install; they are deliberately not listed here, and neither is the sibling
    # package ftquad_msgs_py (pip would look for it on PyPI).
    install_requires=['numpy'],
    extras_require={'test': ['pytest']},
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='ftquad developers',
    maintainer_email='ftquad@example.com',
    description='ftquad simulated world: dynamics, rotors, plant, faults, diagnoser; plant and fault manager nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_simulator = ftquad_sim.nodes.plant_simulator_node:main',
            'fault_manager = ftquad_sim.nodes.fault_manager_node:main',
        ],
    },
)
