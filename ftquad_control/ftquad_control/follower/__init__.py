"""The path follower: both laws, the dynamic compensator (τf, τ̇f), the switch and the rotor limits, and
the command it gives each control period.
"""
