"""The recovery controller (laws/recovery_mpc.py, controller.recovery_*): its prediction model against the
plant, its linearization against central differences and the nonlinear rollout, its QP against scipy's
bounded least squares, its commands within the rotor limits for any state, the follower's hand-back to the
three-rotor law, and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from ftquad_control.follower.path_follower import PathFollower
from ftquad_control.headless import build_follower, simulate
from ftquad_control.laws.recovery_mpc import (
    RecoveryMPC,
    RecoverySettings,
    _extended_derivative,
    box_qp,
    extended_jacobian,
    interval_map,
)
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError
from ftquad_control.tools.metrics import METRIC_KEYS
from ftquad_control.tools.run_report import result_metrics
from ftquad_control.tools.sweep import parse_variation, run_sweep
from ftquad_sim.mixing import mixer_matrix
from ftquad_sim.plant import Plant
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

REALISTIC = CONFIG_DIR / "realistic.yaml"


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return Scenario.from_file(REALISTIC, {"fault.rotor": 2})


@pytest.fixture(scope="module")
def switch_state(scenario):
    """The true extended state (12-state, rotor thrusts) when the controller switches after M2 fails at
    10 s, announced 50 ms late, its projection warm start and its last commands."""
    res = simulate(scenario, 1, duration=10.2, engine="compiled")
    k = int(np.flatnonzero(res.mode[:, 0] != 0)[0])
    z = np.concatenate([res.state[k, 0], np.where([1, 0, 1, 1], res.rotor_thrust[k, 0], 0.0)])
    return z, float(res.lam[k, 0]), res.rotor_command[k - 1, 0].copy()


def _mpc(scenario, **kw) -> RecoveryMPC:
    return RecoveryMPC(scenario.vehicle, scenario.rotors, scenario.path, scenario.speed, 2,
                       RecoverySettings(duration=3.0, **kw))


def test_the_prediction_model_is_the_plant(scenario, switch_state):
    """Φ over 30 ms at 1 ms RK4 steps equals 30 steps of ftquad's Plant (1 ms, lag, M2 dead) to 1e-12."""
    z, _, _ = switch_state
    u = np.array([24.0, 0.0, 13.5, 2.0])
    health = np.array([1.0, 0.0, 1.0, 1.0])
    plant = Plant(scenario.vehicle, scenario.rotors, z[None, :12], initial_thrusts=z[None, 12:])
    plant.set_health(health)
    for _ in range(30):
        plant.step(u[None], 1e-3)
    out = interval_map(z, u, scenario.vehicle, mixer_matrix(scenario.vehicle).T, health,
                       scenario.rotors.time_constant, 0.03, 1e-3)
    assert np.allclose(out[:12], plant.state[0], rtol=0, atol=1e-12)
    live = health > 0
    assert np.allclose(out[12:][live], plant.rotor_thrust[0][live], rtol=0, atol=1e-12)


def test_without_lag_the_thrust_is_the_command(scenario, switch_state):
    z, _, _ = switch_state
    u = np.array([20.0, 0.0, 10.0, 1.0])
    out = interval_map(z, u, scenario.vehicle, mixer_matrix(scenario.vehicle).T, np.array([1.0, 0, 1, 1]),
                       0.0, 0.03, 1e-2)
    assert np.array_equal(out[12:], u)


def test_the_linearization_matches_central_differences(scenario, switch_state):
    z, lam, u0 = switch_state
    mpc = _mpc(scenario)
    mpc.start(z, lam, u0)
    nodes = mpc.rollout(z, mpc.plan)
    base, a, b = mpc.linearize(nodes[:-1], mpc.plan)
    assert np.allclose(base, nodes[1:], rtol=0, atol=1e-12)  # Φ at the rollout's nodes is the rollout
    for k in (0, mpc.n // 2, mpc.n - 1):
        for j in (0, 3, 5, 8, 11, 12, 14):
            e = np.zeros(16)
            e[j] = 1e-4
            fd = (mpc._phi(nodes[k] + e, mpc.plan[k]) - mpc._phi(nodes[k] - e, mpc.plan[k])) / 2e-4
            assert np.allclose(a[k][:, j], fd, rtol=1e-4, atol=1e-6), (k, j)
        for j in (0, 2, 3):
            e = np.zeros(4)
            e[j] = 1e-3
            fd = (mpc._phi(nodes[k], mpc.plan[k] + e) - mpc._phi(nodes[k], mpc.plan[k] - e)) / 2e-3
            assert np.allclose(b[k][:, j], fd, rtol=1e-4, atol=1e-8), (k, j)


@pytest.mark.parametrize("time_constant", [0.03, 0.0])
def test_the_models_jacobian_is_its_central_differences(scenario, time_constant):
    """extended_jacobian against central differences of the extended derivative (eq. (1) with health, mixer
    and lag) at random states, with and without motor lag."""
    rng = np.random.default_rng(11)
    mixer_t = mixer_matrix(scenario.vehicle).T
    health = np.array([1.0, 0.0, 0.7, 1.0])
    for _ in range(20):
        z = np.concatenate([rng.uniform(-1.2, 1.2, 3), rng.normal(0, 5, 3), rng.normal(0, 2, 6),
                            rng.uniform(0, 30, 4)])
        u = rng.uniform(0, 30, 4)
        jz, ju = extended_jacobian(z, u, scenario.vehicle, mixer_t, health, time_constant)
        for j in range(16):
            e = np.zeros(16)
            e[j] = 1e-6
            fd = (_extended_derivative(z + e, u, scenario.vehicle, mixer_t, health, time_constant)
                  - _extended_derivative(z - e, u, scenario.vehicle, mixer_t, health, time_constant)) / 2e-6
            assert np.allclose(jz[:, j], fd, rtol=1e-7, atol=1e-7), j
        for j in range(4):
            e = np.zeros(4)
            e[j] = 1e-6
            fd = (_extended_derivative(z, u + e, scenario.vehicle, mixer_t, health, time_constant)
                  - _extended_derivative(z, u - e, scenario.vehicle, mixer_t, health, time_constant)) / 2e-6
            assert np.allclose(ju[:, j], fd, rtol=1e-7, atol=1e-7), j


@pytest.mark.parametrize("time_constant", [0.03, 0.0])
def test_the_compiled_sensitivities_are_the_numpy_ones(scenario, switch_state, time_constant):
    """The compiled re-plan's sparse variational RK4 (recovery_kernel._sensitivity) against the dense numpy
    one (interval_map(..., sensitivities=True)), with and without motor lag, at the switch state and
    random states."""
    from ftquad_control.compiled.recovery_kernel import DIRECTIONS, STATE, _sensitivity, recovery_constants

    rotors = dataclasses.replace(scenario.rotors, time_constant=time_constant)
    settings_ = RecoverySettings(duration=3.0)
    pc, rc = recovery_constants(scenario.vehicle, rotors, settings_)
    health = np.array([1.0, 0.0, 1.0, 1.0])
    rng = np.random.default_rng(5)
    z0 = switch_state[0]
    for z in [z0] + [z0 + rng.normal(0, 0.3, 16) for _ in range(5)]:
        u = rng.uniform(0, 30, 4)
        _, a, b = interval_map(z, u, scenario.vehicle, mixer_matrix(scenario.vehicle).T, health, time_constant,
                               settings_.interval, settings_.substep, sensitivities=True)
        ca, cb = np.empty((16, 16)), np.empty((16, 4))
        _sensitivity(pc, health, z, u, settings_.interval, np.int64(3), ca, cb, np.empty((6 + 6 * STATE, DIRECTIONS)))
        assert np.allclose(ca, a, rtol=1e-12, atol=1e-12)
        assert np.allclose(cb, b, rtol=1e-12, atol=1e-13)


def test_the_condensed_prediction_is_first_order_in_the_command_change(scenario, switch_state):
    """z̄ + S δU + s against the nonlinear rollout under the changed plan: the error shrinks 4× when δU halves."""
    z, lam, u0 = switch_state
    mpc = _mpc(scenario)
    mpc.start(z, lam, u0)
    nodes, sens, affine = mpc.condense(z)
    rng = np.random.default_rng(3)
    direction = rng.normal(size=sens.shape[2])
    errors = []
    for scale in (0.2, 0.1, 0.05):
        plan = mpc.plan.copy()
        plan[:, mpc.live] += scale * direction.reshape(mpc.n, len(mpc.live))
        exact = mpc.rollout(z, plan)
        predicted = nodes + sens @ (scale * direction) + affine
        errors.append(np.max(np.abs(exact - predicted)))
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.15)
    assert errors[1] / errors[2] == pytest.approx(4.0, rel=0.15)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 30))
def test_box_qp_is_scipys_bounded_least_squares(seed, size):
    rng = np.random.default_rng(seed)
    jac = rng.normal(size=(size + 5, size))
    res = rng.normal(size=size + 5) * 5.0
    lower = -rng.uniform(0.0, 1.0, size)
    upper = rng.uniform(0.0, 1.0, size)
    d = box_qp(jac.T @ jac, jac.T @ res, lower, upper)
    ref = lsq_linear(jac, -res, bounds=(lower, upper), tol=1e-14, method="bvls").x
    assert np.all(d >= lower) and np.all(d <= upper)
    assert np.allclose(d, ref, atol=1e-7)


def test_a_singular_qp_gives_no_step_on_both_engines():
    """A free block singular to machine precision (met in a 23 N sweep: the compiled solve raised and ended
    the sweep) gives NaN, and the re-plan then holds its previous command."""
    from ftquad_control.compiled.recovery_kernel import box_qp_compiled

    hessian = np.zeros((3, 3))
    gradient = np.array([1.0, -1.0, 0.5])
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    assert np.all(np.isnan(box_qp(hessian, gradient, lower, upper)))
    assert np.all(np.isnan(box_qp_compiled(hessian, gradient, lower, upper, 100, 1e-10)))


def test_one_iteration_lowers_the_objective_of_the_linearized_problem(scenario, switch_state):
    """The first re-plan from the switch state: its plan's nonlinear cost is below the held plan's."""
    z, lam, u0 = switch_state
    mpc = _mpc(scenario)
    mpc.start(z, lam, u0)

    def cost(plan):  # the stage residuals alone, from an independent probe
        probe = _mpc(scenario)
        probe.start(z, lam, u0)
        res, _, _ = probe._residuals(probe.rollout(z, plan)[1:], np.full(probe.n, lam))
        return float(np.sum(res ** 2))

    held = mpc.plan.copy()
    first = mpc.replan(z)
    planned = np.vstack([first[None], mpc.plan[:-1]])
    assert cost(planned) < 0.5 * cost(held)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.2, 1.2), min_size=3, max_size=3), st.lists(st.floats(-8, 8), min_size=3, max_size=3),
       st.lists(st.floats(-2, 2), min_size=3, max_size=3), st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       st.integers(1, 4))
def test_every_recovery_command_is_within_the_limits(attitude, rates, offset, velocity, rotor):
    sc = Scenario.from_file(REALISTIC, {"controller.recovery_duration": 0.1})
    follower = build_follower(sc, 1)
    state = sc.initial_state.copy()
    state[0:3], state[3:6], state[6:9], state[9:12] = attitude, rates, state[6:9] + offset, velocity
    follower.announce_fault(rotor)
    for _ in range(20):
        cmd = follower.step(state[None])
        assert follower.recovering[0]
        f = cmd.rotor_thrusts[0]
        assert np.all(f >= sc.rotors.thrust_min) and np.all(f <= sc.rotors.thrust_max)
        assert f[rotor - 1] == 0.0
        assert np.all(np.isfinite(cmd.wrench))


def test_the_recovery_ends_after_its_duration_and_hands_back_to_the_three_rotor_law(switch_state, monkeypatch):
    sc = Scenario.from_file(REALISTIC, {"controller.recovery_duration": 0.06})
    follower = build_follower(sc, 1)
    state = switch_state[0][None, :12].copy()
    replans = []
    original = RecoveryMPC.replan
    monkeypatch.setattr(RecoveryMPC, "replan", lambda self, z: replans.append(len(replans)) or original(self, z))
    follower.announce_fault(2)
    flown = [follower.recovering[0]]
    commands = []
    for _ in range(30):
        commands.append(follower.step(state).rotor_thrusts[0].copy())
        flown.append(follower.recovering[0])
    assert flown == [True] * 30 + [False]  # 0.06 s at 2 ms
    # held over each 30 ms interval (15 periods), re-planned at its start
    assert all(np.array_equal(commands[i], commands[0]) for i in range(15))
    assert all(np.array_equal(commands[i], commands[15]) for i in range(15, 30))
    assert len(replans) == 2
    # the three-rotor law takes over: its compensator at the rotors' total thrust, at rest; the lead restarted
    live = np.array([True, False, True, True])
    assert follower.mode[0] == 2
    assert follower.thrust[0] == pytest.approx(np.sum(follower.thrust_estimate[0][live]), rel=1e-15)
    assert follower.thrust_rate[0] == 0.0
    assert np.all(np.isnan(follower.thrust_prev[0]))
    law_command = follower.step(state).rotor_thrusts[0]
    assert not np.array_equal(law_command, commands[-1])


def test_the_thrust_estimate_is_the_plants_lag_state():
    """The follower's lag-model estimate of the rotor thrusts follows the plant's rotors (RK4 of the lag)."""
    sc = Scenario.from_file(REALISTIC, {"controller.recovery_duration": 0.5})
    follower = build_follower(sc, 1)
    plant = Plant(sc.vehicle, sc.rotors, sc.initial_state[None],
                  initial_thrusts=np.full((1, 4), sc.initial_thrust / 4.0))
    plant.set_health(np.array([1.0, 0.0, 1.0, 1.0]))
    follower.announce_fault(2)
    for _ in range(200):
        cmd = follower.step(plant.measure())
        for _ in range(2):
            plant.step(cmd.rotor_thrusts, 1e-3)
        live = np.array([True, False, True, True])
        assert np.allclose(follower.thrust_estimate[0][live], plant.rotor_thrust[0][live], rtol=0, atol=1e-6)


def test_a_mid_flight_failure_recovers_with_a_smaller_excursion_than_the_law_alone():
    """realistic.yaml's vehicle started on the path at its speed, M2 failing at 1 s (50 ms announcement),
    5 s: the recovery phase against the feasible controller alone, same run otherwise; every command within
    [0, 30] N."""
    speed = 0.3 / np.sqrt(2.0)  # σ′(0) = (1, 0, 1)
    base = {"fault.time": 1.0, "sim.duration": 5.0, "initial.position": [0.0, 1.0, 3.0],
            "initial.velocity": [speed, 0.0, speed]}
    alone = simulate(Scenario.from_file(REALISTIC, {**base, "controller.recovery_duration": 0.0}), 1, engine="compiled")
    sc = Scenario.from_file(REALISTIC, {**base, "controller.recovery_duration": 2.5})
    res = simulate(sc, 1)
    k = int(np.argmax(res.time >= 1.0))
    with_recovery = float(res.true_distance[k:, 0].max())
    without = float(alone.true_distance[k:, 0].max())
    assert res.end[0].name == "COMPLETED"
    assert with_recovery < 0.6 * without, (with_recovery, without)
    assert res.rotor_command.min() >= 0.0 and res.rotor_command.max() <= 30.0


def test_duration_zero_is_the_follower_without_a_recovery_phase():
    """realistic.yaml with controller.recovery_duration 0 (it ships 3.5 s) flies the follower built without
    a recovery phase, command for command."""
    scenario = Scenario.from_file(REALISTIC, {"fault.rotor": 2, "controller.recovery_duration": 0.0})
    a = build_follower(scenario, 1, engine="numpy")
    b = PathFollower(scenario.vehicle, scenario.path, scenario.speed, scenario.gains, scenario.rotors,
                     scenario.control_period, scenario.initial_thrust, engine="numpy", coning=scenario.coning,
                     lag_compensation=scenario.lag_compensation, allocation=scenario.allocation)
    state = scenario.initial_state[None].copy()
    for f in (a, b):
        f.announce_fault(2)
    for _ in range(5):
        assert np.array_equal(a.step(state).rotor_thrusts, b.step(state).rotor_thrusts)


def test_the_compiled_prediction_model_is_the_numpy_one(scenario):
    rng = np.random.default_rng(7)
    settings_ = RecoverySettings(duration=3.0)
    numpy_mpc = RecoveryMPC(scenario.vehicle, scenario.rotors, scenario.path, scenario.speed, 3, settings_)
    compiled = RecoveryMPC(scenario.vehicle, scenario.rotors, scenario.path, scenario.speed, 3, settings_,
                           engine="compiled")
    z = np.concatenate([rng.normal(size=(6, 12)) * 0.4, rng.uniform(0, 30, (6, 4))], axis=1)
    u = rng.uniform(-5, 35, (6, 4))  # beyond the limits too: the model, not the clip
    assert np.allclose(compiled._phi(z, u), numpy_mpc._phi(z, u), rtol=0, atol=1e-12)
    plans = rng.uniform(0, 30, (3, numpy_mpc.n, 4))
    assert np.allclose(compiled.rollout(z[0], plans), numpy_mpc.rollout(z[0], plans), rtol=0, atol=1e-11)


def test_both_engines_fly_the_same_recovery(switch_state):
    """The same commands to 1e-9 N through the hand-back: the engines' laws, models and re-plans agree to
    rounding."""
    sc = Scenario.from_file(REALISTIC, {"controller.recovery_duration": 0.1})
    state = switch_state[0][None, :12].copy()
    followers = [build_follower(sc, 1, engine=e) for e in ("numpy", "compiled")]
    for f in followers:
        f.announce_fault(2)
    for k in range(60):  # through the hand-back at 50 periods
        state[0, 3] += 1e-3  # a slowly changing measurement
        a, b = (f.step(state) for f in followers)
        assert np.allclose(a.rotor_thrusts, b.rotor_thrusts, rtol=0, atol=1e-9), k
        assert a.mode[0] == b.mode[0] == 2
    assert not followers[1].recovering[0]


def test_the_compiled_replan_is_the_numpy_reference(scenario, switch_state):
    """Eight re-plans from the switch state (each from the previous prediction's next node): the compiled
    re-plan (recovery_kernel.replan_compiled, one call) against the numpy reference, commands, plans and
    predictions to 1e-9 (measured 1.1e-12 N, 1.4e-12 N, 9e-13). With the exact derivatives of the model the
    two agree to rounding; the forward differences used before moved the plans by 1e-4 N."""
    z, lam, u0 = switch_state
    settings_ = RecoverySettings(duration=3.0)
    reference, compiled = (
        RecoveryMPC(scenario.vehicle, scenario.rotors, scenario.path, scenario.speed, 2, settings_, engine=e)
        for e in ("numpy", "compiled"))
    for mpc in (reference, compiled):
        mpc.start(z, lam, u0)
    state = z.copy()
    moved = 0.0
    for _ in range(8):
        a = reference.replan(state)
        b = compiled.replan(state)
        assert np.allclose(b, a, rtol=0, atol=1e-9)
        assert np.allclose(compiled.plan, reference.plan, rtol=0, atol=1e-9)
        assert np.allclose(compiled.nodes, reference.nodes, rtol=0, atol=1e-9)
        assert np.allclose(compiled.lam, reference.lam, rtol=0, atol=1e-9)
        assert np.all(b >= compiled.lower) and np.all(b <= compiled.upper)
        moved = max(moved, float(np.max(np.abs(a - u0))))
        state = reference.nodes[0].copy()
    assert moved > 1.0  # the plans do move the rotors


@pytest.mark.parametrize("extra", [{}, {"diagnoser.announce": "diagnosed", "noise.position": 0.005,
                                          "noise.attitude": 0.001}])
def test_the_compiled_closed_loop_flies_the_recovery_as_the_numpy_reference(extra):
    """M2 and M3 failing at 1 s, 1.5 s of recovery, 3 s in all: the compiled loop (closed_loop.recovery_period,
    the compiled re-plan and odometry round trip) against the Python loop on the numpy engine, positions to
    1e-9 m and commands to 1e-8 N (measured 5.6e-14 m and 1.4e-11 N announced, 6.2e-15 m and 6.3e-12 N
    diagnosed with noise). A wrong hand-back or a missing re-plan moves the vehicle by centimetres."""
    speed = 0.3 / np.sqrt(2.0)
    overrides = {"fault.time": 1.0, "sim.duration": 3.0, "initial.position": [0.0, 1.0, 3.0],
                 "initial.velocity": [speed, 0.0, speed], "controller.recovery_duration": 1.5, **extra}
    sc = Scenario.from_file(REALISTIC, overrides)
    rotors = np.array([2, 3])
    reference = simulate(sc, 2, fault_rotor=rotors, engine="numpy")
    compiled = simulate(sc, 2, fault_rotor=rotors, engine="compiled")
    assert [e.name for e in compiled.end] == [e.name for e in reference.end] == ["COMPLETED"] * 2
    assert np.array_equal(compiled.switch_time, reference.switch_time)
    assert np.max(np.abs(compiled.state[:, :, 6:9] - reference.state[:, :, 6:9])) < 1e-9
    assert np.max(np.abs(compiled.rotor_command - reference.rotor_command)) < 1e-8
    assert compiled.rotor_command.min() >= 0.0 and compiled.rotor_command.max() <= 30.0
    # the recovery flew: after the switch the commands are the plan's, not the law's
    alone = simulate(Scenario.from_file(REALISTIC, {**overrides, "controller.recovery_duration": 0.0}), 2,
                     fault_rotor=rotors, engine="compiled")
    after = compiled.time > compiled.switch_time[0]
    assert np.max(np.abs(compiled.rotor_command[after] - alone.rotor_command[after])) > 1.0


@pytest.mark.parametrize("overrides, field", [
    ({"controller.recovery_duration": -1.0}, "controller.recovery_duration"),
    ({"controller.recovery_duration": "long"}, "controller.recovery_duration"),
    ({"controller.recovery_duration": 2.0, "controller.recovery_interval": 0.003}, "controller.recovery_interval"),
    ({"controller.recovery_horizon": 0.01, "controller.recovery_interval": 0.03}, "controller.recovery_horizon"),
    ({"controller.recovery_distance_weight": -5.0}, "controller.recovery_distance_weight"),
    ({"controller.recovery_substep": 0.0}, "controller.recovery_substep"),
])
def test_bad_recovery_parameters_are_refused_by_name(overrides, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        Scenario.from_file(REALISTIC, overrides)


def test_sweep_rows_with_the_recovery_phase_equal_their_single_runs():
    """Issue 12's exactness with the recovery phase (the Python loop, compiled follower, plant and model):
    each vehicle's row, drawn plant mass included, equals its single headless run for every metric."""
    speed = 0.3 / np.sqrt(2.0)
    overrides = {"initial.position": [0.0, 1.0, 3.0], "initial.velocity": [speed, 0.0, speed]}
    vary = [parse_variation(v) for v in ("fault.rotor=1,2,3,4", "fault.time=1:1.5", "plant.vehicle.mass=±3%")]
    report = run_sweep(str(REALISTIC), 3, vary, seed=2, overrides=overrides, duration=3.0, chunk=3)
    for row in report["per_vehicle"]:
        single = result_metrics(simulate(Scenario.from_file(REALISTIC, {**overrides, **row["drawn"]}), duration=3.0))
        for key in METRIC_KEYS:
            assert row[key] == single[key], (row["drawn"], key, row[key], single[key])
