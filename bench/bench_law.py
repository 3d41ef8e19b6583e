"""Figure 1: law evaluation speed, one state and batched, compiled engine vs the numpy reference.

One call = ``law.control(x, lam_guess)`` for one extended state (what the path follower does each
control period, with the projection warm-started at the previous λ*), returning the full
LawOutput (inputs, wrench, rotor thrusts and the Linearization). Paths: the paper's curve and a
user-expression path (s given, and σ only with s derived). Target: ≤ 25 µs per call for the
three-rotor law on the paper's curve.

    .venv/bin/python bench/bench_law.py
"""

from __future__ import annotations

import numpy as np
from _common import best_time, command, figure, header
from ftquad_control.compiled.api import CompiledLaw
from ftquad_control.geometry.paths import path_from_params
from ftquad_control.headless import simulate
from ftquad_control.laws.nominal_law import NominalLaw
from ftquad_control.laws.three_rotor_law import ThreeRotorLaw
from ftquad_control.scenario import CONFIG_DIR, Scenario

TARGET_US = 25.0
EXPRESSION = {
    "path.type": "expression",
    "path.sigma": ["lam", "0.5*sin(2*lam) + cos(lam)", "3 + 0.2*lam**2/(1 + lam**2)"],
    "path.s": ["y2 - 0.5*sin(2*y1) - cos(y1)", "y3 - 3 - 0.2*y1**2/(1 + y1**2)"],
    "path.lambda_min": -20.0,
    "path.lambda_max": 100.0,
}
DERIVED = {k: v for k, v in EXPRESSION.items() if k != "path.s"}


def states_on_a_run(scenario: Scenario, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Extended states and λ* from a 10 s closed-loop run (realistic states, after the transient)."""
    result = simulate(scenario, duration=10.0)
    k = np.linspace(len(result.time) // 2, len(result.time) - 1, n).astype(int)
    x = np.zeros((n, 14))
    x[:, :12] = result.state[k, 0]
    x[:, 12] = result.wrench[k, 0, 0]
    return x, result.lam[k, 0]


def main() -> None:
    header("Figure 1: law evaluation (compiled engine vs numpy reference)")
    scenario = Scenario.from_file(CONFIG_DIR / "paper.yaml")
    paths = {"paper curve": scenario.path, "expression (s given)": path_from_params(EXPRESSION),
             "expression (σ only, s derived)": path_from_params(DERIVED)}
    x, lam = states_on_a_run(scenario, 1024)
    v, sp, g, lim = scenario.vehicle, scenario.speed, scenario.gains, scenario.limits
    print("\nOne state per call (µs per call; warm-started projection):")
    print(f"  {'path':32s} {'law':12s} {'compiled':>10s} {'numpy':>10s} {'speed-up':>9s}")
    results = {}
    for path_name, path in paths.items():
        laws = (("three-rotor", ThreeRotorLaw(v, path, sp, g, 2, lim)), ("nominal", NominalLaw(v, path, sp, g, lim)))
        for law_name, law in laws:
            fast = CompiledLaw(law)
            state, guess = x[:1], lam[:1]
            t_fast, _ = best_time(lambda fast=fast, state=state, guess=guess: fast.control(state, guess))
            t_ref, _ = best_time(lambda law=law, state=state, guess=guess: law.control(state, guess), repeats=3,
                                 min_time=0.3)
            results[(path_name, law_name)] = t_fast
            print(f"  {path_name:32s} {law_name:12s} {t_fast * 1e6:10.2f} {t_ref * 1e6:10.1f} {t_ref / t_fast:8.0f}×")
    t = results[("paper curve", "three-rotor")]
    print()
    figure("three-rotor law, paper curve, one state", t * 1e6, "µs per call", f"≤ {TARGET_US:g} µs",
           t * 1e6 <= TARGET_US, command("bench_law.py"))
    print("\nBatched (three-rotor law, paper curve): states per second")
    print(f"  {'N':>6s} {'compiled':>14s} {'numpy':>14s} {'speed-up':>9s}")
    law = ThreeRotorLaw(v, scenario.path, sp, g, 2, lim)
    fast = CompiledLaw(law)
    for n in (1, 64, 1024):
        xs, guess = x[:n], lam[:n]
        t_fast, _ = best_time(lambda xs=xs, guess=guess: fast.control(xs, guess))
        t_ref, _ = best_time(lambda xs=xs, guess=guess: law.control(xs, guess), repeats=3, min_time=0.3)
        print(f"  {n:6d} {n / t_fast:14.4g} {n / t_ref:14.4g} {t_ref / t_fast:8.1f}×")
        figure(f"batched three-rotor law, N = {n}", n / t_fast, "states/s", reproduce=command("bench_law.py"))
    coning_cost()


def coning_cost() -> None:
    """The feasible law (coning reference) against the seed's law at spinning states of paper_limited.yaml."""
    limited = Scenario.from_file(CONFIG_DIR / "paper_limited.yaml")
    result = simulate(limited, duration=30.0)
    k = np.linspace(len(result.time) // 2, len(result.time) - 1, 64).astype(int)
    x = np.zeros((64, 14))
    x[:, :12] = result.state[k, 0]
    x[:, 12] = result.wrench[k, 0, 0]
    lam = result.lam[k, 0]
    v, sp, g, lim = limited.vehicle, limited.speed, limited.gains, limited.limits
    seed = CompiledLaw(ThreeRotorLaw(v, limited.path, sp, g, 2, lim))
    feasible = CompiledLaw(ThreeRotorLaw(v, limited.path, sp, g, 2, lim, coning=limited.coning))
    times = {"seed": [], "coning": []}
    for i in range(5):  # interleaved, best of each
        for name, law in (("seed", seed), ("coning", feasible)):
            state, guess = x[i:i + 1], lam[i:i + 1]
            t, _ = best_time(lambda law=law, state=state, guess=guess: law.control(state, guess))
            times[name].append(t)
    t_seed, t_coning = min(times["seed"]), min(times["coning"])
    print("\nFeasible three-rotor law (coning reference, bias 0.5 N) vs the seed's law, compiled, one state, "
          "spinning states of paper_limited.yaml:")
    print(f"  seed {t_seed * 1e6:.2f} µs, coning {t_coning * 1e6:.2f} µs per call: {t_coning / t_seed:.3f}×")
    figure("coning law cost relative to the seed's law", t_coning / t_seed, "×", "≤ 2×", t_coning / t_seed <= 2.0,
           command("bench_law.py"))


if __name__ == "__main__":
    main()
