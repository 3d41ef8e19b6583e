"""The live 3D view without ROS: what the ``markers`` node draws, as arrays in world NED (:mod:`.scene`).
"""
