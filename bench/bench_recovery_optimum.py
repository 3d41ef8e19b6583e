"""How small can the excursion after a rotor failure be? Optimal control against ftquad's controller.

For each case (scenario, failed rotor, announcement delay) the feasible controller flies the run; at
its switch to the three-rotor law (the first instant any controller could know of the failure) the
script takes the true state and the rotors' actual thrusts and solves, by direct multiple shooting
and IPOPT (CasADi), for the rotor commands in [f_min, f_max] (piecewise constant over ``--step``,
through the plant's first-order lag, the failed rotor at its health) that minimize the largest
distance to the path over ``--horizon`` seconds, subject to

* a terminal set the three-rotor law can take over from: body rates |(p, q)| ≤ 0.5 rad/s, tilt ≤
  0.25 rad, velocity within 0.15 m/s of the path's speed profile along the tangent;
* optionally an envelope over the whole horizon, ``--max-tilt`` (deg) and ``--max-speed-error``
  (m/s, |v − v_ref t|), to ask what is achievable while flying as tamely as the controller, and a
  distance to the path at the end (``--terminal-distance``, m).

Then the three-rotor law flies on from the replay's end state (:func:`hand_over`), so "whole" is the
excursion of a complete recovery: the optimal phase, then the law.

The commands found are then replayed in ftquad's own plant (``ftquad_sim.plant.Plant``, 1 ms RK4,
lag, limits) and the true distance to the path is taken every ms as the runs' metrics take it
(``headless.true_distance``): the figure printed is
that replay, not the optimizer's own value. It is an achievable excursion (an upper bound on the
optimum, with full knowledge of the state and the model, no noise); it is not a lower bound: IPOPT
finds local optima, from the controller's trajectory as initial guess. Needs CasADi
(``.venv/bin/pip install casadi==3.8.2``, the version measured); not part of ``make test``.

    .venv/bin/python bench/bench_recovery_optimum.py [--rotors 1,2,3,4] [--delays 0.05,0.014]
        [--max-tilt 30] [--max-speed-error 2.0] [--horizon 3] [--terminal-distance 0] [--save DIR]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sympy
from _common import command, figure, header
from ftquad_control.headless import simulate, true_distance
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.cli_common import parse_overrides
from ftquad_sim.mixing import mixer_matrix
from ftquad_sim.plant import Plant

try:
    import casadi as ca
except ImportError:  # pragma: no cover - optional
    ca = None

TERMINAL_RATE = 0.5  # rad/s, |(p, q)| at the end of the horizon
TERMINAL_TILT = 0.25  # rad
TERMINAL_VELOCITY = 0.15  # m/s from v_ref · tangent
ENVELOPE_PENALTY = 100.0  # per unit of envelope violation (exact penalty: 0 when the envelope is met)


@dataclass
class Case:
    label: str
    scenario: Scenario
    rotor: int
    delay: float


@dataclass
class Outcome:
    controller_excursion: float  # m, after the failure, the controller's own run (true state)
    controller_tilt_deg: float  # its largest tilt over the horizon after the switch
    controller_speed_error: float  # m/s, its largest |v − v_ref t| over the horizon after the switch
    before_switch: float  # m, largest distance between the failure and the switch
    optimum: float  # m, the optimizer's value
    replayed: float  # m, the same commands in the plant: largest true distance over the horizon
    replayed_end: float  # m
    peak_time: float  # s after the switch
    max_tilt_deg: float
    spin_at_peak: float  # rad/s
    envelope_violation: float
    handover_max: float  # m, the three-rotor law flying on from the replay's end state: largest distance
    handover_end: float  # m, its distance at the end of that run
    handover_status: str
    solve_s: float
    status: str
    trajectory: dict  # the optimizer's states (12, n+1), thrusts (4, n+1), commands (4, n), λ (n+1,), h


def path_function(scenario: Scenario):
    """σ(λ) and σ'(λ) as CasADi functions of λ, from the path's sympy parametrization."""
    lam = sympy.Symbol("lam", real=True)
    exprs = [e.subs({s: lam for s in e.free_symbols}) for e in scenario.path.sigma_expr]
    lam_ca = ca.SX.sym("lam")
    mapping = {"cos": ca.cos, "sin": ca.sin, "tan": ca.tan, "exp": ca.exp, "sqrt": ca.sqrt, "log": ca.log,
               "atan2": ca.atan2, "cosh": ca.cosh, "sinh": ca.sinh, "tanh": ca.tanh}
    sigma = ca.vertcat(*[sympy.lambdify(lam, e, modules=[mapping, "math"])(lam_ca) * ca.SX.ones(1) for e in exprs])
    return ca.Function("sigma", [lam_ca], [sigma]), ca.Function("dsigma", [lam_ca], [ca.jacobian(sigma, lam_ca)])


def plant_derivative(scenario: Scenario, health: np.ndarray):
    """ẋ, ḟ of the plant (dynamics.state_derivative with the mixer, rotors.py's lag) in CasADi."""
    v, rot = scenario.vehicle, scenario.rotors
    x, f, u = ca.SX.sym("x", 12), ca.SX.sym("f", 4), ca.SX.sym("u", 4)
    tf, tp, tq, tr = ca.vertsplit(ca.DM(mixer_matrix(v)) @ (f * ca.DM(health)))  # eq. (2), health applied
    phi, th, psi, p, q, r = (x[i] for i in range(6))
    c1, s1, c2, s2, c3, s3 = ca.cos(phi), ca.sin(phi), ca.cos(th), ca.sin(th), ca.cos(psi), ca.sin(psi)
    a = q * s1 + r * c1
    ix, iy, iz, kr, kt, m = v.inertia_x, v.inertia_y, v.inertia_z, v.rotational_drag, v.translational_drag, v.mass
    dx = ca.vertcat(
        p + a * s2 / c2, q * c1 - r * s1, a / c2,
        ((iy - iz) * q * r - kr * p + tp) / ix,
        ((iz - ix) * p * r - kr * q + tq) / iy,
        ((ix - iy) * p * q - kr * r + tr) / iz,
        x[9], x[10], x[11],
        -kt / m * x[9] - tf / m * (c1 * s2 * c3 + s1 * s3),
        -kt / m * x[10] - tf / m * (c1 * s2 * s3 - s1 * c3),
        -kt / m * x[11] - tf / m * (c1 * c2) + v.gravity,
    )
    df = (u - f) / rot.time_constant if rot.time_constant > 0 else ca.SX.zeros(4)
    return ca.Function("deriv", [x, f, u], [dx, df])


def step_function(deriv, h: float, substeps: int):
    """RK4 over one command interval h (s), the command held; ``substeps`` RK4 steps."""
    x, f, u = ca.SX.sym("x", 12), ca.SX.sym("f", 4), ca.SX.sym("u", 4)
    dt = h / substeps
    X, F = x, f
    for _ in range(substeps):
        k1x, k1f = deriv(X, F, u)
        k2x, k2f = deriv(X + dt / 2 * k1x, F + dt / 2 * k1f, u)
        k3x, k3f = deriv(X + dt / 2 * k2x, F + dt / 2 * k2f, u)
        k4x, k4f = deriv(X + dt * k3x, F + dt * k3f, u)
        X = X + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        F = F + dt / 6 * (k1f + 2 * k2f + 2 * k3f + k4f)
    return ca.Function("step", [x, f, u], [X, F])


def replay(scenario: Scenario, health: np.ndarray, x0: np.ndarray, f0: np.ndarray, commands: np.ndarray,
           h: float) -> tuple[np.ndarray, np.ndarray]:
    """The commands (K, 4), N, each held h s, in ftquad's plant at 1 ms: positions every ms, m, and the end state."""
    plant = Plant(scenario.vehicle, scenario.rotors, x0[None], initial_thrusts=f0[None])
    plant.set_health(health)
    per = int(round(h / 1e-3))
    positions = [x0[6:9].copy()]
    for c in commands:
        for _ in range(per):
            plant.step(c[None], 1e-3)
            positions.append(plant.state[0, 6:9].copy())
    return np.array(positions), plant.state[0].copy()


def hand_over(scenario: Scenario, rotor: int, state: np.ndarray, thrusts: np.ndarray,
              duration: float = 20.0) -> tuple[float, float, str]:
    """The feasible controller's three-rotor law flying on from ``state`` (the failure announced at t = 0).

    Returns the largest and the final true distance to the path (m) and how the run ended. The
    simulator restarts the rotors' lag states at τf/4 each (τf = the sum of the applied ``thrusts``, N),
    not at the optimizer's per-rotor thrusts, and the law's own states (dynamic extension, lead filter,
    projection) restart too: a jolt the real hand-over would not have (docs/feasible_control.md §6b).
    """
    v = scenario.vehicle
    sc = Scenario.from_params({
        **scenario.params, "fault.rotor": rotor, "fault.time": 0.0, "fault.detection_delay": 0.0,
        "initial.thrust_ratio": float(np.sum(thrusts) / (v.mass * v.gravity)),
        "initial.position": state[6:9].tolist(), "initial.attitude": state[0:3].tolist(),
        "initial.velocity": state[9:12].tolist(), "initial.body_rates": state[3:6].tolist(),
        "sim.duration": duration}, name=scenario.name)
    res = simulate(sc, 1, engine="compiled")
    d = res.true_distance[:, 0]
    return float(d.max()), float(d[-1]), res.end[0].name.lower()


def solve(case: Case, horizon: float, h: float, max_tilt_deg: float, max_speed_error: float,
          terminal_distance: float = 0.0) -> Outcome:
    sc = case.scenario
    # the whole run: the controller's excursion is its largest after the failure, not the horizon's
    res = simulate(sc, 1, duration=max(sc.duration, sc.fault.time + case.delay + horizon + 2.0), engine="compiled")
    k_fault = int(np.argmax(res.time >= sc.fault.time))
    switched = np.flatnonzero(res.mode[:, 0] != 0)
    if len(switched) == 0:
        raise SystemExit(f"{case.label}: the controller never switched to the three-rotor law")
    k_sw = int(switched[0])
    x0 = res.state[k_sw, 0].astype(float)
    health = np.ones(4)
    health[case.rotor - 1] = sc.fault.health
    # rotor_thrust is applied thrust (health included): the dead rotor's own lag state does not act
    f0 = np.where(health > 0, res.rotor_thrust[k_sw, 0] / np.where(health > 0, health, 1.0), 0.0)
    before = float(res.true_distance[k_fault:k_sw + 1, 0].max())
    controller = float(res.true_distance[k_fault:, 0].max())
    per = float(res.time[1] - res.time[0])
    n = int(round(horizon / h))
    v_ref = float(sc.speed.derivatives(np.array([res.arc_length[k_sw, 0]]))[0, 0])  # m/s, held over the horizon

    sigma, dsigma = path_function(sc)
    window = slice(k_sw, int(np.searchsorted(res.time, res.time[k_sw] + horizon)) + 1)
    st = res.state[window, 0]
    ctl_tilt = float(np.degrees(np.arccos(np.clip(np.cos(st[:, 0]) * np.cos(st[:, 1]), -1, 1)).max()))
    tangents = np.array([np.asarray(dsigma(v)).ravel() for v in res.lam[window, 0]])
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    ctl_speed_error = float(np.linalg.norm(st[:, 9:12] - v_ref * tangents, axis=1).max())
    step = step_function(plant_derivative(sc, health), h, max(1, int(round(h / 5e-3))))
    opti = ca.Opti()
    X, F, U, L = opti.variable(12, n + 1), opti.variable(4, n + 1), opti.variable(4, n), opti.variable(1, n + 1)
    e = opti.variable()
    slack = opti.variable(2, n + 1)
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(F[:, 0] == f0)
    for k in range(n):
        xn, fn = step(X[:, k], F[:, k], U[:, k])
        opti.subject_to(X[:, k + 1] == xn)
        opti.subject_to(F[:, k + 1] == fn)
    lo, hi = sc.rotors.thrust_min, sc.rotors.thrust_max
    for i in range(4):
        if health[i] == 0.0:
            opti.subject_to(U[i, :] == 0.0)
        else:
            opti.subject_to(opti.bounded(lo, U[i, :], hi))
    opti.subject_to(ca.vec(slack) >= 0)
    for k in range(n + 1):
        opti.subject_to(ca.sumsqr(X[6:9, k] - sigma(L[k])) <= e ** 2)
        tangent = dsigma(L[k]) / ca.norm_2(dsigma(L[k]))
        if max_tilt_deg > 0:
            opti.subject_to(ca.cos(X[0, k]) * ca.cos(X[1, k]) + slack[0, k] >= np.cos(np.radians(max_tilt_deg)))
        if max_speed_error > 0:
            opti.subject_to(ca.norm_2(X[9:12, k] - v_ref * tangent) - slack[1, k] <= max_speed_error)
    opti.subject_to(opti.bounded(-1.3, ca.vec(X[0:2, :]), 1.3))  # clear of the Euler singularity
    tangent_end = dsigma(L[n]) / ca.norm_2(dsigma(L[n]))
    opti.subject_to(ca.sumsqr(X[9:12, n] - v_ref * tangent_end) <= TERMINAL_VELOCITY ** 2)
    opti.subject_to(ca.sumsqr(X[3:5, n]) <= TERMINAL_RATE ** 2)
    opti.subject_to(X[0, n] ** 2 + X[1, n] ** 2 <= TERMINAL_TILT ** 2)
    if terminal_distance > 0:
        opti.subject_to(ca.sumsqr(X[6:9, n] - sigma(L[n])) <= terminal_distance ** 2)
    opti.subject_to(e >= 0)
    smooth = ca.sumsqr(U[:, 1:] - U[:, :-1])
    opti.minimize(e + ENVELOPE_PENALTY * ca.sum2(ca.sum1(slack)) * h + 1e-5 * smooth
                  + 1e-4 * h * ca.sumsqr(X[3:5, :]))
    idx = np.minimum(k_sw + np.round(np.arange(n + 1) * h / per).astype(int), len(res.time) - 1)
    opti.set_initial(X, res.state[idx, 0].T)
    thrust_hist = res.rotor_thrust[idx, 0] / np.where(health > 0, health, 1.0)
    opti.set_initial(F, np.where(health > 0, thrust_hist, 0.0).T)
    opti.set_initial(U, np.where(health > 0, res.rotor_command[idx[:-1], 0], 0.0).T)
    opti.set_initial(L, res.lam[idx, 0])
    opti.set_initial(e, controller)
    opti.set_initial(slack, 0.1)
    opti.solver("ipopt", {"print_time": False, "expand": True},
                {"max_iter": 3000, "print_level": 0, "tol": 1e-7, "acceptable_tol": 1e-5, "mu_strategy": "adaptive",
                 "sb": "yes"})
    start = time.perf_counter()
    try:
        sol = opti.solve()
        status = "optimal"
    except RuntimeError:
        sol = opti.debug
        status = "not converged: " + str(opti.stats().get("return_status"))
    solve_s = time.perf_counter() - start
    Xo, Uo, Lo = sol.value(X), np.atleast_2d(sol.value(U)), np.atleast_1d(sol.value(L))
    positions, x_end = replay(sc, health, x0, f0, Uo.T, h)
    # the true distance as the runs' own metrics take it (Newton projection), warm-started at the optimizer's λ
    sample_t = np.arange(len(positions)) * 1e-3
    dist = true_distance(sc.path, positions, np.interp(sample_t, np.arange(n + 1) * h, Lo))
    tilt = np.arccos(np.clip(np.cos(Xo[0]) * np.cos(Xo[1]), -1, 1))
    k_peak = int(np.argmax(dist))
    applied_end = np.atleast_2d(sol.value(F))[:, -1] * health
    hand_max, hand_end, hand_status = hand_over(sc, case.rotor, x_end, applied_end)
    return Outcome(
        controller_excursion=controller, controller_tilt_deg=ctl_tilt, controller_speed_error=ctl_speed_error,
        before_switch=before, optimum=float(sol.value(e)),
        replayed=max(before, float(dist.max())), replayed_end=float(dist[-1]),
        peak_time=k_peak * 1e-3, max_tilt_deg=float(np.degrees(tilt.max())),
        spin_at_peak=float(Xo[5, min(int(round(k_peak * 1e-3 / h)), n)]),
        envelope_violation=float(np.max(sol.value(slack))), handover_max=hand_max, handover_end=hand_end,
        handover_status=hand_status, solve_s=solve_s, status=status,
        trajectory={"state": Xo, "thrust": sol.value(F), "command": Uo, "lam": Lo, "h": h, "x0": x0, "f0": f0})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(CONFIG_DIR / "realistic.yaml"))
    ap.add_argument("--rotors", default="2", help="failed rotors, e.g. 1,2,3,4")
    ap.add_argument("--delays", default="0.05,0.014",
                    help="announcement delays, s (0.014: the diagnoser's on realistic.yaml)")
    ap.add_argument("--horizon", type=float, default=3.0, help="s after the switch")
    ap.add_argument("--step", type=float, default=0.01, help="command interval, s")
    ap.add_argument("--max-tilt", type=float, default=30.0, help="deg, envelope over the horizon (0: none)")
    ap.add_argument("--max-speed-error", type=float, default=2.0,
                    help="m/s, |v − v_ref t| envelope (0: none; 2.0: about the controller's own on realistic.yaml)")
    ap.add_argument("--terminal-distance", type=float, default=0.0,
                    help="m, the distance to the path at the end of the horizon (0: free)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override, as ftquad_headless (e.g. fault.time=5)")
    ap.add_argument("--save", default="", help="directory: write each case's optimal trajectory (.npz) there")
    args = ap.parse_args(argv)
    if ca is None:  # an optional dependency: make bench goes on without it
        print("SKIPPED bench_recovery_optimum: needs CasADi (.venv/bin/pip install casadi==3.8.2)")
        return 0
    header("achievable excursion after a rotor failure (optimal control, replayed in the plant) vs the controller")
    print(f"#   horizon {args.horizon} s, commands every {args.step * 1e3:.0f} ms, envelope: tilt "
          f"{args.max_tilt or 'free'} deg, speed error {args.max_speed_error or 'free'} m/s, terminal distance "
          f"{args.terminal_distance or 'free'} m")
    print("#   ratio = the controller's excursion / the whole recovery's (max of replayed and law max)")
    print(f"{'case':34} {'controller':>10} {'tilt°':>6} {'v err':>6} {'optimum':>8} {'replayed':>8} {'ratio':>6} "
          f"{'peak s':>6} "
          f"{'tilt°':>6} {'r@peak':>6} {'env.':>6} {'law max':>7} {'law end':>8} {'solve s':>7}  status")
    for rotor in (int(r) for r in args.rotors.split(",")):
        for delay in (float(d) for d in args.delays.split(",")):
            sc = Scenario.from_file(args.config, {**parse_overrides(args.set), "fault.rotor": rotor,
                                                  "fault.detection_delay": delay, "diagnoser.announce": "injected"})
            case = Case(f"M{rotor}, announced {delay * 1e3:.0f} ms late", sc, rotor, delay)
            o = solve(case, args.horizon, args.step, args.max_tilt, args.max_speed_error, args.terminal_distance)
            whole = max(o.replayed, o.handover_max)  # the optimal 3 s, then the law: the whole recovery
            print(f"{case.label:34} {o.controller_excursion:10.3f} {o.controller_tilt_deg:6.1f} "
                  f"{o.controller_speed_error:6.2f} {o.optimum:8.3f} {o.replayed:8.3f} "
                  f"{o.controller_excursion / whole:6.2f} {o.peak_time:6.2f} {o.max_tilt_deg:6.1f} "
                  f"{o.spin_at_peak:6.2f} {o.envelope_violation:6.3f} {o.handover_max:7.3f} {o.handover_end:8.1e} "
                  f"{o.solve_s:7.1f}  {o.status}, then {o.handover_status}", flush=True)
            if args.save:
                Path(args.save).mkdir(parents=True, exist_ok=True)
                np.savez(Path(args.save) / f"M{rotor}_{delay * 1e3:.0f}ms.npz", **o.trajectory)
            figure(f"achievable excursion (optimal {args.horizon:g} s, then the law), {case.label}", whole, "m",
                   target="≤ 0.3 m", met=whole <= 0.3,
                   reproduce=command("bench_recovery_optimum.py", "--rotors", str(rotor), "--delays", str(delay),
                                     "--max-tilt", str(args.max_tilt), "--max-speed-error", str(args.max_speed_error),
                                     *(["--horizon", str(args.horizon)] if args.horizon != 3.0 else []),
                                     *(["--terminal-distance", str(args.terminal_distance)]
                                       if args.terminal_distance else []),
                                     *[f"--set {item}" for item in args.set]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
