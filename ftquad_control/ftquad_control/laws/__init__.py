"""The path-following laws: gains, position derivatives, the transverse feedback linearization shared by
both laws, the nominal four-rotor law, the three-rotor law and its coning reference.

Plain numpy, no ROS; the compiled twins are in :mod:`ftquad_control.compiled`.
"""
