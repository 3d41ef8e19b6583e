# Realistic actuators: the mid-flight fault of midflight_fault.yaml with rotor thrust limited to
# [0, f_max] and first-order motor lag, flown by the coning law with the motor-lag lead, the
# priority allocation and faster chain poles after the failure (fault_*_poles). With the fault
# announced 50 ms after it happens (fault.detection_delay below) this run (M2 at 10 s) completes:
# 0.85 m largest excursion, within 5 mm from 5.6 s after the failure, 0.35 mm at 40 s; announced by
# the residual diagnoser (--set diagnoser.announce=diagnosed, 14 ms) 0.45 m. The seed's law
# (coning_bias: 0, lag_compensation: false, allocation: clip, fault poles = the four-rotor poles)
# is lost either way. See docs/feasible_control.md.
#
# A standard ROS 2 params file: every ftquad node takes it with
#   --ros-args --params-file config/paper.yaml
# and the headless runner reads the same keys. Units: SI (kg, m, s, N, N·m, rad).
# Frames: world NED (z down, gravity +z), body FRD, ZYX Euler angles.
/**:
  ros__parameters:
    scenario:
      name: realistic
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
      limited: true
      thrust_min: 0.0             # N: rotors only push
      thrust_max: 30.0            # N per rotor (thrust/weight 2.7 with four rotors)
      time_constant: 0.03         # s, first-order motor lag
    noise:
      attitude: 0.0
      body_rate: 0.0
      position: 0.0
      velocity: 0.0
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
      announce: injected
    controller:
      law: fault_tolerant
      period: 0.002               # s
      transversal_poles: [-2.0, -2.5, -3.0, -3.5]
      tangential_poles: [-1.5, -2.0, -2.5]
      yaw_poles: [-2.0, -3.0]
      # After the failure (the three-rotor law) faster chains, the speed chain as fast as the transversal:
      # with the seed's single set the along-path push of the spin-up goes unanswered and M1/M3 failures
      # are lost (docs/feasible_control.md §6a). Unset: the four-rotor poles, as the seed.
      fault_transversal_poles: [-3.0, -3.5, -4.0, -4.5]
      fault_tangential_poles: [-5.0, -5.5, -6.0]
      yaw_reference: 0.0
      coning_bias: 0.5            # N: the coning law (0: the seed's law exactly), docs/feasible_control.md
      coning_spin: 4.0            # rad/s: full bias above this spin rate
      lag_compensation: true      # lead the rotor commands by rotors.time_constant
      lag_lead_bandwidth: 100.0   # rad/s: low-pass of the lead (its gain on measurement noise)
      allocation: priority        # commands within the rotor limits: keep τf, then the two-sided torque (clip: each rotor on its own)
      # For 3.5 s after the announcement a receding-horizon plan flies the rotors (re-planned every 30 ms
      # over 1.2 s, one real-time iteration each), then the three-rotor law: the spin-up transient no law
      # of the seed's form flies well (docs/feasible_control.md §6c). 0: the three-rotor law at once.
      recovery_duration: 3.5      # s
      recovery_horizon: 1.2       # s
      recovery_interval: 0.03     # s, re-plan interval and command hold
      recovery_distance_weight: 300.0
      recovery_velocity_weight: 0.3
    sim:
      step: 0.001                 # s, RK4
      duration: 40.0              # s
      lockstep: true
