"""ftquad's controller: path geometry, the laws, the path follower, their compiled kernels, the
``path_follower`` and ``markers`` nodes, the scenario (world + controller) and the tools.

Sub-packages: ``geometry`` (jets, expressions, paths, speed profiles), ``laws`` (gains, transverse
feedback, nominal and three-rotor laws, coning), ``follower`` (the path follower and its command),
``compiled`` (numba kernels of the same), ``view`` (what the live 3D view shows), ``nodes`` (the
ROS nodes), ``tools`` (command-line tools, metrics, figures). ``scenario`` and ``headless`` (the
closed loop without ROS) sit at the top.
"""
