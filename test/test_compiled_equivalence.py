"""The compiled engine against the numpy reference: laws, plant, follower and the closed loop.

The numpy modules are the readable reference (and are checked independently, e.g. test_laws_lie);
here every quantity the compiled kernels produce must match them to rounding: linearization fields,
inputs and rotor thrusts at random states near five kinds of path (rtol 1e-10), and headless runs
of the shipped scenarios (positions within 1e-9 m).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.compiled import EngineError, numba_available, resolve_engine
from ftquad_control.geometry.paths import path_from_params
from ftquad_control.geometry.speed_profile import SpeedProfile
from ftquad_control.laws.gains import Gains
from ftquad_control.laws.nominal_law import NominalLaw
from ftquad_control.laws.three_rotor_law import ThreeRotorLaw
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError
from ftquad_sim.plant import Plant
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import VehicleParams

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba is not installed (compiled engine)")

VEHICLE = VehicleParams(inertia_y=0.21)  # I_x ≠ I_y ≠ I_z: every gyroscopic term matters

PATHS = {
    "paper_curve": {"path.type": "paper_curve", "path.lambda_min": -20.0, "path.lambda_max": 100.0},
    "line": {"path.type": "line", "path.point": [0.5, -1.0, -2.0], "path.direction": [1.0, 2.0, -0.5]},
    "circle": {"path.type": "circle", "path.center": [1.0, -0.5, -2.0], "path.radius": 1.5},
    "helix": {"path.type": "helix", "path.center": [0.5, 1.0, -1.0], "path.radius": 1.2, "path.climb": -0.25},
    # user expressions with s given: exercises log, tan, division and integer powers on the tapes
    "expression": {
        "path.type": "expression",
        "path.sigma": ["lam", "log(2 + lam**2)", "tan(lam/3) - 1"],
        "path.s": ["y2 - log(2 + y1**2)", "y3 - tan(y1/3) + 1"],
        "path.lambda_min": -3.0,
        "path.lambda_max": 3.0,
    },
    # σ only (s derived from the normal frame): cosh, atan, exp. (A σ with more transcendental terms
    # takes paths.Path minutes to build: sympy.simplify of |σ′|².)
    "expression_derived": {
        "path.type": "expression",
        "path.sigma": ["lam", "cosh(lam/4)", "atan(lam) + exp(-lam**2/2)"],
        "path.lambda_min": -3.0,
        "path.lambda_max": 3.0,
    },
}
LAW_MODES = (0, 2, 1, 3, 4)  # nominal, then the three-rotor law for each failed rotor


def law_for(mode: int, path, speed: SpeedProfile):
    if mode == 0:
        return NominalLaw(VEHICLE, path, speed, Gains())
    return ThreeRotorLaw(VEHICLE, path, speed, Gains(), failed_rotor=mode)


def states_near(path, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Extended states near the path (offset ≤ 0.15 m, moving ~along it) and the λ drawn."""
    lo, hi = path.lambda_range
    if not path.closed:
        lo, hi = max(lo, -3.0), min(hi, 6.0)
    lam = rng.uniform(lo, hi, n)
    points = path.sample(lam)
    tangent = path.sample(lam + 1e-6) - path.sample(lam - 1e-6)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    x = np.zeros((n, 14))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    x[:, 6:9] = points + 0.15 * rng.uniform(0.2, 1.0, (n, 1)) * direction
    x[:, 9:12] = 0.3 * tangent + rng.normal(scale=0.2, size=(n, 3))
    x[:, 0:2] = rng.uniform(-0.3, 0.3, (n, 2))
    x[:, 2] = rng.uniform(-math.pi, math.pi, n)
    x[:, 3:5] = rng.uniform(-0.6, 0.6, (n, 2))
    x[:, 5] = rng.uniform(-10.0, 10.0, n)
    x[:, 12] = VEHICLE.hover_thrust * rng.uniform(0.8, 1.2, n)
    x[:, 13] = rng.uniform(-5.0, 5.0, n)
    return x, lam


def assert_field(actual, expected, what: str, rtol: float = 1e-10):
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, (what, actual.shape, expected.shape)
    if expected.size == 0:
        return
    scale = max(1.0, float(np.nanmax(np.abs(expected))) if np.any(np.isfinite(expected)) else 1.0)
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale, err_msg=what)


LIN_FIELDS = ("xi", "eta", "zeta", "mu", "mu_dot", "drift", "decoupling", "det", "lam", "tube_margin", "distance")


def assert_same_output(out, ref, label: str):
    for name in LIN_FIELDS:
        assert_field(getattr(out.linearization, name), getattr(ref.linearization, name), f"{label}: {name}")
    np.testing.assert_array_equal(out.linearization.status, ref.linearization.status, err_msg=f"{label}: status")
    assert out.linearization.input_names == ref.linearization.input_names
    for name in ("inputs", "wrench", "rotor_thrusts"):
        assert_field(getattr(out, name), getattr(ref, name), f"{label}: {name}")


@pytest.fixture(scope="module")
def paths():
    return {name: path_from_params(params) for name, params in PATHS.items()}


@pytest.mark.parametrize("path_name", list(PATHS))
def test_laws_match_reference_near_path(paths, path_name):
    from ftquad_control.compiled.api import CompiledLaw

    path = paths[path_name]
    rng = np.random.default_rng(7 + list(PATHS).index(path_name))
    speed = SpeedProfile(0.3) if path_name != "helix" else SpeedProfile.from_params(
        {"speed.profile": "expression", "speed.expression": "0.3 + 0.1*sin(arc/2)"})
    x, lam = states_near(path, rng, 24)
    for mode in LAW_MODES:
        law = law_for(mode, path, speed)
        fast = CompiledLaw(law)
        for guess in (None, lam):  # global search and warm start
            assert_same_output(fast.control(x, guess), law.control(x, guess), f"{path_name} mode {mode}")
        lin, ref = fast.linearize(x), law.linearize(x)
        for name in LIN_FIELDS:
            assert_field(getattr(lin, name), getattr(ref, name), f"{path_name} mode {mode} linearize: {name}")
        np.testing.assert_array_equal(lin.status, ref.status)


def test_laws_match_reference_at_singular_and_bad_states(paths):
    """Non-finite entries, low thrust, Euler singularity, outside the tube: same status, same
    (finite) fallback inputs."""
    from ftquad_control.compiled.api import CompiledLaw

    path = paths["paper_curve"]
    base = np.zeros(14)
    base[6:9] = [0.1, 0.95, 3.1]
    base[12] = VEHICLE.hover_thrust
    cases = []
    for index, value in ((0, np.nan), (7, np.inf), (13, -np.inf), (12, 0.01), (1, math.pi / 2), (0, math.pi / 2)):
        x = base.copy()
        x[index] = value
        cases.append(x)
    far = base.copy()
    far[6:9] = [0.0, 3.0, 8.0]  # beyond the focal distance of the curve: outside the tube
    cases.append(far)
    on_path = base.copy()
    on_path[6:9] = [0.4, math.cos(0.4), math.sin(0.4) + 3]
    cases.append(on_path)
    x = np.array(cases)
    for mode in LAW_MODES:
        law = law_for(mode, path, SpeedProfile(0.3))
        out, ref = CompiledLaw(law).control(x), law.control(x)
        np.testing.assert_array_equal(out.linearization.status, ref.linearization.status)
        assert np.all(np.isfinite(out.inputs)) and np.all(np.isfinite(out.rotor_thrusts))
        ok = ref.linearization.status == 0
        for name in ("inputs", "wrench", "rotor_thrusts"):
            assert_field(getattr(out, name)[~ok], getattr(ref, name)[~ok], f"fallback {name}")
            assert_field(getattr(out, name)[ok], getattr(ref, name)[ok], f"ok {name}")


def test_tape_elementary_functions_match_jets():
    """Every opcode of the tapes against jets.py on random order-5 jets."""

    from ftquad_control.compiled import layout as L
    from ftquad_control.compiled.tape import build_tape, eval_tape, pack_tapes
    from ftquad_control.geometry.expressions import compile_vector, parse_expression
    from ftquad_control.geometry.jets import Jet

    texts = ["sin(y1)*cos(y1)", "tan(y1)", "exp(y2)", "log(y3)", "sqrt(y3)", "atan(y1)", "sinh(y2)", "cosh(y2)",
             "tanh(y1)", "y3**1.5", "y3**-2", "y1**3 + y2**4", "y3**y2", "2**y1", "y1/y3 - 3*y2/(1 + y3)",
             "1/y3", "pi*y1 + 4"]
    exprs = [parse_expression(t, ["y1", "y2", "y3"], "test") for t in texts]
    packed = pack_tapes([build_tape(exprs, ["y1", "y2", "y3"])])
    reference = compile_vector(exprs, ["y1", "y2", "y3"])
    rng = np.random.default_rng(3)
    for _ in range(5):
        c = rng.normal(size=(3, 6))
        c[2, 0] = rng.uniform(0.5, 2.0)  # log, sqrt, real powers need y3 > 0
        W = np.zeros((L.W_TAPE + len(packed.value), L.SCRATCH_WIDTH))
        inputs = np.zeros((3, L.SCRATCH_WIDTH))
        inputs[:, :6] = c
        eval_tape(packed.code, packed.value, 0, len(packed.value), inputs, np.int64(6), W[L.W_TAPE:], W)
        expected = reference(*[Jet(c[i].copy()) for i in range(3)])
        for text, out, ref in zip(texts, packed.outputs[0], expected, strict=True):
            ref_c = ref.c if isinstance(ref, Jet) else np.r_[ref, np.zeros(5)]
            np.testing.assert_allclose(W[L.W_TAPE + out, :6], ref_c, rtol=1e-11, atol=1e-11, err_msg=text)


def test_compiled_plant_matches_plant():
    from ftquad_sim.compiled_plant import CompiledPlant

    rng = np.random.default_rng(11)
    rotors = RotorParams(thrust_min=0.0, thrust_max=14.0, time_constant=0.03)
    x0 = np.zeros((4, 12))
    x0[:, 0:3] = rng.uniform(-0.3, 0.3, (4, 3))
    x0[:, 3:6] = rng.uniform(-1, 1, (4, 3))
    x0[:, 9:12] = rng.uniform(-1, 1, (4, 3))
    for rot in (rotors, RotorParams()):
        ref, fast = Plant(VEHICLE, rot, x0), CompiledPlant(VEHICLE, rot, x0)
        health = np.ones((4, 4))
        health[1, 2] = 0.0
        health[3, 0] = 0.4
        ref.set_health(health)
        fast.set_health(health)
        for _ in range(300):
            command = rng.uniform(-2.0, 18.0, (4, 4))
            ref.step(command, 0.001)
            fast.step(command, 0.001)
        np.testing.assert_allclose(fast.state, ref.state, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast.rotor_thrust, ref.rotor_thrust, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(fast.saturated_steps, ref.saturated_steps)
        with pytest.raises(ValueError, match="non-finite"):
            fast.step(np.full(4, np.nan), 0.001)


def test_compiled_plant_of_one_vehicle_matches_plant():
    """One vehicle's (4,) commands (a ROS plant's every step) take their own path through the step."""
    from ftquad_sim.compiled_plant import CompiledPlant

    rng = np.random.default_rng(12)
    rotors = RotorParams(thrust_min=0.0, thrust_max=14.0, time_constant=0.03)
    x0 = np.zeros(12)
    x0[3:6] = (0.2, -0.4, 1.0)
    ref, fast = Plant(VEHICLE, rotors, x0), CompiledPlant(VEHICLE, rotors, x0)
    for k in range(300):
        command = rng.uniform(-2.0, 18.0, 4)
        sent = command.copy()
        ref.step(command, 0.001)
        fast.step(command if k % 2 else np.repeat(command, 2)[::2], 0.001)  # and a strided view
        np.testing.assert_array_equal(command, sent)  # the caller's command is not clipped in place
    np.testing.assert_allclose(fast.state, ref.state, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(fast.saturated_steps, ref.saturated_steps)
    for bad in (np.nan, np.inf, -np.inf):
        command = np.full(4, 3.0)
        command[2] = bad
        with pytest.raises(ValueError, match="non-finite"):
            fast.step(command, 0.001)
    np.testing.assert_allclose(fast.state, ref.state, rtol=1e-12, atol=1e-12)  # nothing integrated


def test_follower_matches_reference_through_a_switch(paths):
    from ftquad_control.follower.path_follower import PathFollower

    rotors = RotorParams(thrust_min=0.0, thrust_max=16.0)
    kwargs = dict(vehicle=VEHICLE, path=paths["paper_curve"], speed=SpeedProfile(0.3), gains=Gains(), rotors=rotors,
                  control_period=0.002, initial_thrust=VEHICLE.hover_thrust, size=3)
    ref, fast = PathFollower(**kwargs, engine="numpy"), PathFollower(**kwargs, engine="compiled")
    assert fast.engine == "compiled" and ref.engine == "numpy"
    rng = np.random.default_rng(5)
    x, _ = states_near(paths["paper_curve"], rng, 3)

    def same_linearizations(step, a, b):
        assert a.linearizations.keys() == b.linearizations.keys()
        for mode, (idx, lin) in a.linearizations.items():
            ridx, rlin = b.linearizations[mode]
            np.testing.assert_array_equal(idx, ridx)
            for name in LIN_FIELDS:
                assert_field(getattr(lin, name), getattr(rlin, name), f"step {step} mode {mode}: {name}")

    # the compiled engine builds a command's linearizations when first read: every other step's
    # are read only after the run, so they must still be that step's
    unread = []
    for step in range(40):
        if step == 10:
            for f in (ref, fast):
                f.announce_fault(2, np.array([True, False, True]))
        if step == 25:
            for f in (ref, fast):
                f.announce_fault(1, np.array([False, True, False]))
        measured = x[:, :12].copy()
        a, b = fast.step(measured), ref.step(measured)
        for name in ("rotor_thrusts", "wrench", "inputs", "distance", "speed", "arc_length", "yaw_rate", "det"):
            assert_field(getattr(a, name), getattr(b, name), f"step {step}: {name}")
        for name in ("mode", "status", "saturated"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"step {step}: {name}")
        if step % 2:
            unread.append((step, a, b))
        else:
            same_linearizations(step, a, b)
        for name in ("thrust", "thrust_rate", "lam"):
            assert_field(getattr(fast, name), getattr(ref, name), f"step {step}: follower.{name}")
        x[:, 6:9] += 0.002 * x[:, 9:12]
    for step, a, b in unread:
        same_linearizations(step, a, b)
    with pytest.raises(ValueError, match="expected shape"):
        fast.step(np.zeros((2, 12)))


RUN_FIELDS = ("state", "rotor_command", "rotor_thrust", "wrench", "distance", "speed", "arc_length", "lam",
              "yaw_rate", "det")


def assert_same_run(a, b):
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_allclose(a.state[..., 6:9], b.state[..., 6:9], rtol=0, atol=1e-9)  # positions within 1e-9 m
    for name in RUN_FIELDS:
        assert_field(getattr(a, name), getattr(b, name), name, rtol=1e-9)
    for name in ("mode", "status", "saturated", "fault_rotor"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("fault_time", "fault_health", "switch_time"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.end == b.end


def both_engines(scenario, **kwargs):
    from ftquad_control.headless import simulate

    return simulate(scenario, engine="compiled", **kwargs), simulate(scenario, engine="numpy", **kwargs)


@pytest.mark.parametrize("name,overrides", [
    ("paper.yaml", {}),
    ("midflight_fault.yaml", {}),
    ("midflight_fault.yaml", {"fault.time": 1.5}),  # the switch to the three-rotor law inside the run
    ("realistic.yaml", {"fault.time": 1.0, "noise.position": 0.01, "noise.attitude": 0.002, "noise.seed": 4,
                        "controller.recovery_duration": 0.0}),  # the recovery's engines: test_recovery_mpc.py
])
def test_headless_runs_match_reference(name, overrides):
    scenario = Scenario.from_file(CONFIG_DIR / name, overrides)
    assert_same_run(*both_engines(scenario, duration=3.0 if not overrides.get("noise.seed") else 2.0))


def test_headless_batch_with_ended_vehicles_matches_reference():
    """Per-vehicle faults, one vehicle diverging at once (frozen while the others fly), nominal-only law."""
    # The paper's start is ≈ 3 m from the curve; vehicle 1 starts ≥ 4.5 m away and ends at once.
    scenario = Scenario.from_file(CONFIG_DIR / "midflight_fault.yaml", {"sim.divergence_distance": 4.0})
    x0 = np.tile(scenario.initial_state, (3, 1))
    x0[1, 6:9] += [0.0, 0.0, -2.0]
    x0[2, 6:9] += [0.1, -0.05, 0.05]
    kwargs = dict(size=3, initial_states=x0, fault_rotor=[2, 1, 4], fault_time=[0.4, 0.2, 0.6], detection_delay=0.02,
                  duration=1.0)
    a, b = both_engines(scenario, **kwargs)
    assert [e.label for e in a.end] == ["completed", "diverged", "completed"]
    assert np.all(np.isfinite(a.switch_time[[0, 2]]))
    assert_same_run(a, b)
    nominal = Scenario.from_file(CONFIG_DIR / "midflight_fault.yaml", {"controller.law": "nominal_only"})
    assert_same_run(*both_engines(nominal, duration=0.6, fault_time=0.2))


def test_headless_stops_when_every_vehicle_ended():
    scenario = Scenario.from_file(CONFIG_DIR / "paper.yaml", {"sim.divergence_distance": 0.2})
    x0 = np.tile(scenario.initial_state, (2, 1))
    x0[:, 8] += 1.0
    a, b = both_engines(scenario, size=2, initial_states=x0, fault_time=0.1)
    assert len(a.time) == 1 and a.end[0].label == "diverged"
    assert np.all(np.isnan(a.switch_time))  # the fault came after the last period
    assert_same_run(a, b)


def test_engine_selection():
    from ftquad_control.headless import simulate

    assert resolve_engine(None) == "compiled" and resolve_engine("numpy") == "numpy"
    with pytest.raises(EngineError, match="unknown engine"):
        resolve_engine("fortran")
    bogus = Scenario.from_file(CONFIG_DIR / "paper.yaml", {"sim.engine": "fortran"})
    with pytest.raises(EngineError, match="sim.engine"):
        simulate(bogus, duration=0.01)
    assert isinstance(EngineError("x"), ValueError) and not isinstance(EngineError("x"), ScenarioError)
    forced = Scenario.from_file(CONFIG_DIR / "paper.yaml", {"sim.engine": "numpy"})
    assert simulate(forced, duration=0.01).end[0].label == "completed"


def test_each_kernel_compiled_once():
    """A literal int passed to a kernel compiles a separate copy of its whole call tree (compile time
    ×2 per literal); the kernels pass runtime ints. Checked on the dispatchers used above."""
    import numba
    from ftquad_control.compiled import closed_loop, follower_kernel, law_kernel, path_kernel, tape, taylor

    for module in (taylor, tape, path_kernel, law_kernel, follower_kernel, closed_loop):
        for name in dir(module):
            f = getattr(module, name)
            if isinstance(f, numba.core.registry.CPUDispatcher) and f.__module__ == module.__name__:
                assert len(f.signatures) <= 1, (module.__name__, name, f.signatures)
