"""ftquad's simulated world: vehicle, dynamics, rotor mixing and rotors, the plant (numpy and
compiled), the residual diagnoser, the world part of a scenario (``world``), the engine choice, and
the ``plant_simulator`` and ``fault_manager`` nodes (``nodes``). Nothing of the controller.
"""
