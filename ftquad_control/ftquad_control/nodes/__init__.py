"""The controller's ROS 2 node: ``path_follower`` (thin adapter: parameters to objects, messages to arrays).
"""
