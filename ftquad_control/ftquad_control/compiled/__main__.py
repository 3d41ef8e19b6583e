"""``python -m ftquad_control.compiled``: compile (or load from numba's cache) every compiled kernel.

The first use of the compiled engine after an install or an edit of a kernel compiles it (about a
minute on two cores); run this once (``make install`` does) so nodes, tests and tools start at
once. Prints what each entry point took.
"""

from __future__ import annotations

import sys
import time

from . import numba_available


def warm_up(say=print) -> float:
    import numpy as np
    from ftquad_sim.compiled_diagnosis import CompiledResidualDiagnoser
    from ftquad_sim.compiled_plant import CompiledPlant

    from ftquad_control.laws.three_rotor_law import ThreeRotorLaw

    from ..headless import build_follower, simulate
    from ..scenario import CONFIG_DIR, Scenario
    from .api import CompiledLaw

    total = time.perf_counter()
    scenario = Scenario.from_file(CONFIG_DIR / "paper.yaml")
    steps = [
        ("laws (CompiledLaw)", lambda: CompiledLaw(ThreeRotorLaw(scenario.vehicle, scenario.path, scenario.speed,
                                                                 scenario.gains, 2)).control(
            np.r_[scenario.initial_state, scenario.initial_thrust, 0.0])),
        ("path follower (PathFollower.step)", lambda: build_follower(scenario, engine="compiled").step(
            scenario.initial_state)),
        ("headless loop (simulate)", lambda: simulate(scenario, duration=0.01, engine="compiled")),
        # a follower with a recovery phase warms its re-plan kernel up as it is built
        ("recovery re-plan (RecoveryMPC.replan)", lambda: build_follower(
            Scenario.from_file(CONFIG_DIR / "realistic.yaml"), engine="compiled")),
        ("plant (CompiledPlant.step)", lambda: CompiledPlant(scenario.vehicle, scenario.rotors,
                                                             scenario.initial_state).step(np.full(4, 11.0), 0.001)),
        ("residual diagnoser (fault manager)", lambda: CompiledResidualDiagnoser(
            scenario.vehicle, scenario.rotors, scenario.control_period).update(np.zeros(3), None)),
    ]
    for label, step in steps:
        start = time.perf_counter()
        step()
        say(f"  {label:38s} {time.perf_counter() - start:6.2f} s")
    return time.perf_counter() - total


def main() -> int:
    if not numba_available():
        print("numba is not installed: the numpy engine is used (pip install numba==0.68.1 for the compiled one)")
        return 0
    print("compiling the ftquad kernels (or loading them from numba's cache):")
    print(f"  total {warm_up():.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
