"""Figure 3, what limits it: the follower's cost by part, and whether vehicles as SIMD lanes pay in numba.

Issue 12's 5000 vehicle-s per s needs ≤ 0.8 µs per vehicle-period per core, the whole loop costs
~3.5 µs (``bench_sweep.py``), and the law is ~90 % of the follower. This script measures

1. the law's cost by part on the states of a real run (midflight_fault.yaml, 20 s, one vehicle): the
   position derivatives, the path's Newton projection, its derivative table and arc length, the whole
   path evaluation (closest-point Taylor coefficients, the s tape on the position jets, the gradient
   rows), and the whole law;
2. the struct-of-arrays restructure the issue proposes, on its simplest kernel: the plant's RK4 step
   written with the vehicles as the innermost ("lane") index, 8 lanes (a compile-time count, one
   AVX-512 register of doubles) and 256 lanes (a run-time count), against the scalar kernel
   (``ftquad_sim.compiled_plant.plant_step``) on the same 256 vehicles. Same operations in the same
   order, so the results must be bit-identical (checked); and how many of the lane kernel's
   floating-point instructions numba's LLVM emitted packed (…pd on more than one lane) rather than
   scalar (…sd).

    .venv/bin/python bench/bench_lanes.py
"""

from __future__ import annotations

import collections
import math
import re
import time

import numba
import numpy as np
from _common import command, figure, header
from ftquad_control.compiled import layout as L
from ftquad_control.compiled.closed_loop import loop_data
from ftquad_control.compiled.law_kernel import law_state, new_scratch, position_derivatives
from ftquad_control.compiled.path_kernel import arc_length, derivative_table, evaluate, project
from ftquad_control.compiled.taylor import FACTORIALS
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_sim.compiled_plant import (
    PC_GRAVITY,
    PC_INERTIA_X,
    PC_INERTIA_Y,
    PC_INERTIA_Z,
    PC_MASS,
    PC_MIXER,
    PC_ROTATIONAL_DRAG,
    PC_THRUST_MAX,
    PC_THRUST_MIN,
    PC_TIME_CONSTANT,
    PC_TRANSLATIONAL_DRAG,
    new_plant_scratch,
    plant_constants,
    plant_step,
)

BLOCKS = (8, 32, 64)  # compile-time lane counts tried (8: one AVX-512 register of doubles)
# The study's kernels are compiled here (no disk cache: they are not the engine's).
lane_kernel = numba.njit(error_model="numpy", nogil=True, _nrt=False)

# --- 1. the law by part -------------------------------------------------------------------------------


@lane_kernel
def _law_parts(law, states, W, part):
    """Run the law's first ``part`` stages over states (n, 14); 4: the whole law_state."""
    ys, y_c, G = W[L.W_Y:L.W_Y + 5], W[L.W_YC:L.W_YC + 3], W[L.W_G:L.W_G + 3]
    omega_dot, y0 = W[L.W_OMEGA_DOT], W[L.W_POINT]
    s, pi, grads = W[L.W_S:L.W_S + 2], W[L.W_PI], W[L.W_GRADS:L.W_GRADS + 3]
    lam, acc = math.nan, 0.0
    for k in range(states.shape[0]):
        x = states[k]
        position_derivatives(law, 0, x, ys, G, omega_dot)
        for c in range(3):
            for j in range(5):
                y_c[c, j] = ys[j, c] / FACTORIALS[j]
            y0[c] = y_c[c, 0]
        if part >= 1 and part < 3:
            lam = project(law, y0, lam, W)
            acc += lam
        if part == 2:
            derivative_table(law, lam, W)
            acc += arc_length(law, lam, W)
        if part == 3:
            lam, _, dist = evaluate(law, y_c, lam, s, pi, grads, W)
            acc += dist
    return acc


@numba.njit(error_model="numpy", nogil=True)
def _law_whole(law, states, W):
    rec, status = np.zeros(L.RECORD_SIZE), np.zeros(2, dtype=np.int64)
    lam, acc = math.nan, 0.0
    for k in range(states.shape[0]):
        law_state(law, 0, states[k], lam, rec, status, W)
        lam = rec[L.R_LAM]
        acc += rec[L.R_INPUTS]
    return acc


def law_breakdown(scenario: Scenario) -> dict[str, float]:
    """µs per call of each cumulative stage of the nominal law, best of 5."""
    run = simulate(scenario, duration=20.0, fault_time=30.0)
    states = np.zeros((run.state.shape[0], 14))
    states[:, :12] = run.state[:, 0, :]
    states[:, 12] = scenario.initial_thrust
    law = loop_data(scenario, 10).follower.law
    W = new_scratch(law)
    timings = {}
    labels = ("position derivatives", "+ Newton projection", "+ derivative table, arc length",
              "position derivatives + whole path evaluation")
    for part, label in enumerate(labels):
        _law_parts(law, states[:5], W, part)
        timings[label] = _best(lambda part=part: _law_parts(law, states, W, part)) / len(states) * 1e6
    _law_whole(law, states[:5], W)
    timings["whole law (law_state)"] = _best(lambda: _law_whole(law, states, W)) / len(states) * 1e6
    return timings


# --- 2. the plant step with vehicles as lanes ----------------------------------------------------------


@lane_kernel
def _derivative_lanes(x, wrench, pc, out, trig, lanes):
    """compiled_plant.state_derivative for ``lanes`` vehicles, every array (rows, lanes)."""
    for v in range(lanes):
        trig[0, v], trig[1, v] = math.cos(x[0, v]), math.sin(x[0, v])
        trig[2, v], trig[3, v] = math.cos(x[1, v]), math.sin(x[1, v])
        trig[4, v], trig[5, v] = math.cos(x[2, v]), math.sin(x[2, v])
    for v in range(lanes):
        c1, s1, c2, s2, c3, s3 = trig[0, v], trig[1, v], trig[2, v], trig[3, v], trig[4, v], trig[5, v]
        p, q, r = x[3, v], x[4, v], x[5, v]
        a = q * s1 + r * c1
        out[0, v] = p + a * s2 / c2
        out[1, v] = q * c1 - r * s1
        out[2, v] = a / c2
        ix, iy, iz, kr = pc[PC_INERTIA_X, v], pc[PC_INERTIA_Y, v], pc[PC_INERTIA_Z, v], pc[PC_ROTATIONAL_DRAG, v]
        out[3, v] = ((iy - iz) * q * r - kr * p + wrench[1, v]) / ix
        out[4, v] = ((iz - ix) * p * r - kr * q + wrench[2, v]) / iy
        out[5, v] = ((ix - iy) * p * q - kr * r + wrench[3, v]) / iz
        out[6, v], out[7, v], out[8, v] = x[9, v], x[10, v], x[11, v]
        drag = pc[PC_TRANSLATIONAL_DRAG, v] / pc[PC_MASS, v]
        thrust = wrench[0, v] / pc[PC_MASS, v]
        out[9, v] = -drag * x[9, v] - thrust * (c1 * s2 * c3 + s1 * s3)
        out[10, v] = -drag * x[10, v] - thrust * (c1 * s2 * s3 - s1 * c3)
        out[11, v] = -drag * x[11, v] - thrust * (c1 * c2) + pc[PC_GRAVITY, v]


@lane_kernel
def _stage_lanes(pc, x, f, health, command, kx, kf, wrench, trig, lanes):
    for j in range(4):
        for v in range(lanes):
            acc = 0.0
            for i in range(4):
                acc += (f[i, v] * health[i, v]) * pc[PC_MIXER + 4 * j + i, v]
            wrench[j, v] = acc
    _derivative_lanes(x, wrench, pc, kx, trig, lanes)
    for i in range(4):
        for v in range(lanes):
            tau = pc[PC_TIME_CONSTANT, v]
            kf[i, v] = (command[i, v] - f[i, v]) / tau if tau > 0 else 0.0


@lane_kernel
def _plant_step_lanes(pc, x, f, health, command_in, dt, saturated, ws, kx, kf, lanes):
    """compiled_plant.plant_step for ``lanes`` vehicles (same operations, same order)."""
    command, wrench, xs, fs, trig = ws[0], ws[1], ws[2], ws[3], ws[4]
    for i in range(4):
        for v in range(lanes):
            c = min(max(command_in[i, v], pc[PC_THRUST_MIN, v]), pc[PC_THRUST_MAX, v])
            if c != command_in[i, v]:
                saturated[i, v] += 1
            command[i, v] = c
            if pc[PC_TIME_CONSTANT, v] == 0:
                f[i, v] = c
    _stage_lanes(pc, x, f, health, command, kx[0], kf[0], wrench, trig, lanes)
    for s in range(1, 4):
        h = 1.0 if s == 3 else 0.5
        for j in range(12):
            for v in range(lanes):
                xs[j, v] = x[j, v] + h * dt * kx[s - 1, j, v]
        for j in range(4):
            for v in range(lanes):
                fs[j, v] = f[j, v] + h * dt * kf[s - 1, j, v]
        _stage_lanes(pc, xs, fs, health, command, kx[s], kf[s], wrench, trig, lanes)
    for j in range(12):
        for v in range(lanes):
            x[j, v] = x[j, v] + (dt / 6.0) * (kx[0, j, v] + 2 * kx[1, j, v] + 2 * kx[2, j, v] + kx[3, j, v])
    for j in range(4):
        for v in range(lanes):
            if pc[PC_TIME_CONSTANT, v] > 0:
                f[j, v] = f[j, v] + (dt / 6.0) * (kf[0, j, v] + 2 * kf[1, j, v] + 2 * kf[2, j, v] + kf[3, j, v])


def _blocks_of(lanes: int):
    """fly(...): every block of ``lanes`` vehicles (blocks, rows, lanes) ``steps`` plant steps, the lane
    count a compile-time constant (numba freezes the closure's int)."""

    @lane_kernel
    def fly(pc, x, f, health, command, dt, saturated, ws, kx, kf, steps):
        for b in range(x.shape[0]):
            for _ in range(steps):
                _plant_step_lanes(pc[b], x[b], f[b], health[b], command[b], dt, saturated[b], ws, kx, kf, lanes)

    return fly


@lane_kernel
def _fly_lanes(pc, x, f, health, command, dt, saturated, ws, kx, kf, steps):
    """All vehicles as lanes of one SoA block (a run-time lane count) ``steps`` plant steps."""
    for _ in range(steps):
        _plant_step_lanes(pc, x, f, health, command, dt, saturated, ws, kx, kf, x.shape[1])


@numba.njit(error_model="numpy", nogil=True)
def _fly_scalar(pcs, x, f, health, command, dt, saturated, steps):
    ws = new_plant_scratch()
    for v in range(x.shape[0]):  # vehicle-major, as the sweep's loop
        for _ in range(steps):
            plant_step(pcs[v], x[v], f[v], health[v], command[v], dt, saturated[v], ws)


def _packed_share(dispatcher) -> tuple[int, int]:
    """(packed, scalar) double-precision arithmetic instructions in a compiled function's machine code."""
    asm = "\n".join(dispatcher.inspect_asm().values())
    ops = collections.Counter(re.findall(r"\bv(add|sub|mul|div|fmadd\w*|max|min)(pd|sd)\b", asm))
    packed = sum(n for (_, kind), n in ops.items() if kind == "pd")
    return packed, sum(ops.values()) - packed


def plant_lanes(scenario: Scenario, vehicles: int = 256, steps: int = 400) -> dict[str, float]:
    """ns per vehicle-step of the scalar kernel and the lane kernels on the same vehicles, and the checks."""
    rng = np.random.default_rng(0)
    pcs = np.tile(plant_constants(scenario.plant_vehicle, scenario.plant_rotors), (vehicles, 1))
    pcs[:, PC_MASS] *= rng.uniform(0.9, 1.1, vehicles)  # each vehicle its own plant, as a mismatch sweep
    pcs[::2, PC_TIME_CONSTANT] = 0.03
    hover = scenario.vehicle.hover_thrust / 4
    x0 = rng.normal(0.0, 0.05, (vehicles, 12))
    f0 = hover + rng.uniform(-0.01, 0.01, (vehicles, 4))
    c0 = f0 + rng.uniform(-0.001, 0.001, (vehicles, 4))
    health = np.ones((vehicles, 4))
    health[::4, 1] = 0.0
    dt = scenario.plant_step
    out = {}

    x, f, sat = x0.copy(), f0.copy(), np.zeros((vehicles, 4), dtype=np.int64)
    _fly_scalar(pcs, x.copy(), f.copy(), health, c0, dt, sat.copy(), 1)
    out["scalar kernel (vehicle-major)"] = _best(lambda: _fly_scalar(pcs, x, f, health, c0, dt, sat, steps),
                                                 repeats=1) / (vehicles * steps) * 1e9
    reference = x.copy()

    def soa(a, blocks):  # (vehicles, rows) -> (blocks, rows, vehicles / blocks)
        return np.ascontiguousarray(a.reshape(blocks, vehicles // blocks, -1).transpose(0, 2, 1))

    for label, blocks, fly in [(f"SoA, blocks of {n} lanes", vehicles // n, _blocks_of(n)) for n in BLOCKS] + \
            [(f"SoA, {vehicles} lanes (run-time count)", 1, _fly_lanes)]:
        lanes = vehicles // blocks
        ws, kx, kf = np.zeros((5, 12, lanes)), np.zeros((4, 12, lanes)), np.zeros((4, 4, lanes))
        P, H, C = soa(pcs, blocks), soa(health, blocks), soa(c0, blocks)
        X, F, S = soa(x0, blocks), soa(f0, blocks), soa(np.zeros((vehicles, 4), dtype=np.int64), blocks)
        if blocks == 1:
            P, H, C, X, F, S = P[0], H[0], C[0], X[0], F[0], S[0]
        fly(P, X.copy(), F.copy(), H, C, dt, S.copy(), ws, kx, kf, 1)
        out[label] = _best(lambda fly=fly, P=P, X=X, F=F, H=H, C=C, S=S, ws=ws, kx=kx, kf=kf:
                           fly(P, X, F, H, C, dt, S, ws, kx, kf, steps), repeats=1) / (vehicles * steps) * 1e9
        flat = X.reshape(blocks, 12, lanes).transpose(0, 2, 1).reshape(vehicles, 12)
        out[f"{label}: bit-identical"] = float(np.array_equal(flat, reference))
        packed, scalar = _packed_share(fly)
        out[f"{label}: packed share"] = packed / max(packed + scalar, 1)
    return out


def _best(fn, repeats: int = 5) -> float:
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    header("Figure 3, what limits it: the law by part; the plant step with vehicles as SIMD lanes")
    scenario = Scenario.from_file(CONFIG_DIR / "midflight_fault.yaml")
    parts = law_breakdown(scenario)
    print("\n  The nominal law by part, µs per call (cumulative stages, best of 5, one core):")
    for label, us in parts.items():
        print(f"    {label:46s} {us:6.3f}")
    whole = parts["whole law (law_state)"]
    path_share = (parts["position derivatives + whole path evaluation"] - parts["position derivatives"]) / whole
    newton = parts["+ Newton projection"] - parts["position derivatives"]
    figure("share of the law spent evaluating the path (projection, jets, tapes)", 100 * path_share, "%",
           note=f"of {whole:.2f} µs per call; the Newton projection alone {newton:.2f} µs",
           reproduce=command("bench_lanes.py"))

    realistic = Scenario.from_file(CONFIG_DIR / "realistic.yaml")
    lanes = plant_lanes(realistic)
    print("\n  The plant's RK4 step, 256 vehicles (own masses, half with a 30 ms motor lag), ns per vehicle-step:")
    scalar = lanes["scalar kernel (vehicle-major)"]
    labels = [label for label in lanes if ":" not in label]
    for label in labels:
        extra = ""
        if label != "scalar kernel (vehicle-major)":
            extra = (f"   {scalar / lanes[label]:.2f}× the scalar; bit-identical: "
                     f"{'yes' if lanes[label + ': bit-identical'] else 'NO'}; packed FP instructions "
                     f"{100 * lanes[label + ': packed share']:.0f} %")
        print(f"    {label:32s} {lanes[label]:7.1f}{extra}")
    best_soa = min(lanes[label] for label in labels[1:])
    figure("SoA plant step (vehicles as lanes) against the scalar kernel", scalar / best_soa, "× (speed-up)",
           note="numba gives its array arguments no 'noalias', so LLVM's vectorizers need run-time alias checks "
           "across a dozen arrays per loop and mostly emit scalar code, and math.sin/cos have no vector form "
           "without SVML (absent here): the restructure needs explicit SIMD (llvmlite vector types, or C), "
           "not numba loops", reproduce=command("bench_lanes.py"))


if __name__ == "__main__":
    main()
