# Diagnosed mid-flight fault: as midflight_fault.yaml, but with sensor noise on odometry and the
# failure announced by the residual-based diagnoser (it sees only odometry and the rotor commands),
# not at injection. Run it through ROS: ftquad_run config/diagnosed_fault.yaml
#
# A standard ROS 2 params file: every ftquad node takes it with
#   --ros-args --params-file config/paper.yaml
# and the headless runner reads the same keys. Units: SI (kg, m, s, N, N·m, rad).
# Frames: world NED (z down, gravity +z), body FRD, ZYX Euler angles.
/**:
  ros__parameters:
    scenario:
      name: diagnosed_fault
    vehicle:
      # Section VII: m = 4.493 kg, I_x = I_y = 0.177, I_z = 0.344 kg·m², l = 0.1 m, g = 9.8 m/s².
      mass: 4.493
      inertia_x: 0.177
      inertia_y: 0.177
      inertia_z: 0.344
      arm_length: 0.1
      gravity: 9.8
      # Not given by the seed (see README "Values the seed omits"):
      # k_t, k_r of the order of the Hector quadrotor's drag model (the seed's refs [20], [21]);
      # d = rotor torque/thrust ratio of a ~10-inch propeller.
      translational_drag: 0.12    # k_t, N·s/m
      rotational_drag: 0.074      # k_r, N·m·s/rad
      drag_thrust_ratio: 0.016    # d, m
    rotors:
      limited: false              # the seed's simulation has no thrust limits
      thrust_min: 0.0             # N (used only when limited: true)
      thrust_max: 30.0            # N
      time_constant: 0.0          # s, no motor lag
    noise:
      attitude: 0.001             # rad (1σ)
      body_rate: 0.002            # rad/s
      position: 0.005             # m
      velocity: 0.005             # m/s
      seed: 0
    path:
      type: paper_curve           # σ(λ) = (λ, cos λ, sin λ + 3)
      lambda_min: -20.0
      lambda_max: 100.0
    speed:
      profile: constant
      value: 0.3                  # m/s along the path
    initial:
      position: [0.0, 0.9, 0.0]   # m, the seed's solid dot
      attitude: [0.0, 0.0, 0.0]
      velocity: [0.0, 0.0, 0.0]
      body_rates: [0.0, 0.0, 0.0]
      thrust_ratio: 1.0           # τf(0) = m g
    fault:
      rotor: 2                    # M2 fails ...
      time: 10.0                  # ... at t = 10 s, in nominal flight
      health: 0.0                 # total loss
      detection_delay: 0.05       # s, headless runner; the ROS diagnoser measures its own
    diagnoser:
      announce: diagnosed          # the residual-based diagnoser announces
    controller:
      law: fault_tolerant
      period: 0.002               # s
      transversal_poles: [-2.0, -2.5, -3.0, -3.5]
      tangential_poles: [-1.5, -2.0, -2.5]
      yaw_poles: [-2.0, -3.0]
      yaw_reference: 0.0
    sim:
      step: 0.001                 # s, RK4
      duration: 40.0              # s
      lockstep: true
