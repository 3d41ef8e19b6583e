"""Geometry of the path: Taylor jets, safe expressions, paths (σ, s, π and their derivatives), speed profiles.

Plain numpy, no ROS: what the laws differentiate.
"""
