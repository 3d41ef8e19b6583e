# The seed's simulation (Section VII) with rotors a real vehicle has: thrust in [0, 30] N per rotor
# (thrust/weight 2.7 on four rotors, 1.36 on the remaining three), no motor lag. The seed's law
# (controller.coning_bias: 0) diverges here; the coning reference keeps the rotor opposite the
# failed one near 0.5 N instead of on its 0 N limit (docs/feasible_control.md).
#
# A standard ROS 2 params file: every ftquad node takes it with
#   --ros-args --params-file config/paper.yaml
# and the headless runner reads the same keys. Units: SI (kg, m, s, N, N·m, rad).
# Frames: world NED (z down, gravity +z), body FRD, ZYX Euler angles.
/**:
  ros__parameters:
    scenario:
      name: paper_limited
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
      limited: true               # real rotors: thrust in [thrust_min, thrust_max]
      thrust_min: 0.0             # N (used only when limited: true)
      thrust_max: 30.0            # N
      time_constant: 0.0          # s, no motor lag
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
      time: 0.0                   # ... from t = 0 (the seed's simulation)
      health: 0.0                 # total loss
      detection_delay: 0.0        # the seed assumes the failure is known at once
      recovery_time: -1.0         # s; < 0: the rotor never recovers (ROS fault manager only)
    diagnoser:
      announce: injected          # injected: announce at fault.time + detection_delay (the seed);
                                  # diagnosed: announce what the residual detector isolates
      window: 10                  # control periods summed in the body-rate residual
      persistence: 3              # consecutive ticks the test must hold
      min_loss: 0.45              # lowest lost thrust fraction announced
      min_match: 0.8              # fraction of the residual the rotor's signature must explain
      min_significance: 8.0       # residual along the signature, in noise standard deviations
      residual_floor: 1.0e-4      # rad/s per period, model-error allowance
      # body_rate_noise (rad/s) defaults to noise.body_rate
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
      coning_bias: 0.5            # N on the rotor opposite the failed one (0: the seed's law exactly)
      coning_spin: 4.0            # rad/s: full bias above this spin rate
      allocation: priority        # commands within the rotor limits: keep τf, then the two-sided torque (clip: each rotor on its own)
    sim:
      step: 0.001                 # s, RK4
      duration: 60.0              # s
      lockstep: true              # false: paced by real_time_factor
      real_time_factor: 1.0       # paced mode only
    lockstep:                     # ROS nodes only (wall-clock seconds)
      wait_for_fault_manager: true
      timeout: 10.0               # a tick unanswered this long ends the run (lockstep_timeout)
      startup_timeout: 60.0       # the same for the first tick
      resend_period: 0.5          # an unanswered tick is sent again after this
