"""The simulated world's ROS 2 nodes: ``plant_simulator`` and ``fault_manager``.
"""
