"""The rotor allocation (controller.allocation): commands within the limits by construction, the priority
order it promises checked on sums and differences of the thrusts, bit-equal to the law where nothing binds,
and the same in both engines."""

from __future__ import annotations

import numpy as np
import pytest
from ftquad_control.compiled.follower_kernel import allocate_priority
from ftquad_control.headless import simulate
from ftquad_control.laws.allocation import ADJACENT_ROTORS, allocate
from ftquad_control.laws.coning import OPPOSITE_ROTOR
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError
from hypothesis import given, settings
from hypothesis import strategies as st

LO, HI = 0.0, 30.0
thrust = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(thrust, min_size=4, max_size=4), st.integers(0, 4), st.sampled_from(["priority", "clip"]))
def test_every_command_is_within_the_limits(wanted, mode, method):
    f = np.array([wanted])
    commands, changed = allocate(f, np.array([mode]), LO, HI, method)
    assert np.all(commands >= LO) and np.all(commands <= HI)
    assert np.array_equal(changed, commands != f)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(LO, HI), min_size=4, max_size=4), st.integers(0, 4))
def test_where_no_limit_binds_the_commands_are_the_laws_thrusts_bit_for_bit(wanted, mode):
    f = np.array([wanted])
    commands, changed = allocate(f, np.array([mode]), LO, HI, "priority")
    assert np.array_equal(commands, f) and not changed.any()


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_a_negative_opposite_rotor_keeps_the_total_thrust_and_the_two_sided_torque(failed):
    """Opp wanted at −5 N: it gets 0 N, the pair carries the 5 N (the total is the law's) with its
    difference (the two-sided torque) unchanged. Clipping instead adds 5 N of thrust."""
    o = OPPOSITE_ROTOR[failed] - 1
    a, b = (r - 1 for r in ADJACENT_ROTORS[failed])
    f = np.zeros((1, 4))
    f[0, o], f[0, a], f[0, b] = -5.0, 24.0, 22.0
    commands, _ = allocate(f, np.array([failed]), LO, HI, "priority")
    assert commands[0, o] == 0.0
    assert commands.sum() == pytest.approx(f.sum(), abs=1e-12)
    assert commands[0, a] - commands[0, b] == pytest.approx(2.0, abs=1e-12)
    clipped, _ = allocate(f, np.array([failed]), LO, HI, "clip")
    assert clipped.sum() == pytest.approx(f.sum() + 5.0, abs=1e-12)


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_at_the_upper_limit_the_two_sided_torque_comes_before_the_total_thrust(failed):
    o = OPPOSITE_ROTOR[failed] - 1
    a, b = (r - 1 for r in ADJACENT_ROTORS[failed])
    f = np.zeros((1, 4))
    f[0, o], f[0, a], f[0, b] = 0.0, 33.0, 25.0  # the pair wants 58 N with a difference of 8 N
    commands, _ = allocate(f, np.array([failed]), LO, HI, "priority")
    assert commands[0, a] == HI and commands[0, a] - commands[0, b] == pytest.approx(8.0, abs=1e-12)
    clipped, _ = allocate(f, np.array([failed]), LO, HI, "clip")
    assert clipped[0, a] - clipped[0, b] == pytest.approx(5.0)  # clipping loses 3 N of the difference


def test_the_compiled_allocation_equals_the_numpy_one():
    rng = np.random.default_rng(7)
    wanted = rng.uniform(-20.0, 50.0, (2000, 4))
    wanted[::3] = rng.uniform(LO, HI, (len(wanted[::3]), 4))  # a third with nothing binding
    mode = rng.integers(0, 5, 2000)
    expected, _ = allocate(wanted, mode, LO, HI, "priority")
    out = np.empty(4)
    for i in range(len(wanted)):
        allocate_priority(int(mode[i]), wanted[i], LO, HI, out)
        assert np.array_equal(out, expected[i]), (mode[i], wanted[i], out, expected[i])


def test_with_unbounded_rotors_the_priority_allocation_is_the_seeds_law():
    """paper.yaml (thrust unbounded): the closed loop with priority and with clip allocation is one run."""
    runs = [simulate(Scenario.from_file(CONFIG_DIR / "paper.yaml", {"sim.duration": 2.0,
                                                                   "controller.allocation": method}))
            for method in ("priority", "clip")]
    assert np.array_equal(runs[0].rotor_command, runs[1].rotor_command)
    assert np.array_equal(runs[0].state, runs[1].state)


def test_the_engines_agree_in_closed_loop_with_the_allocation_binding():
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"fault.time": 0.2, "fault.detection_delay": 0.014,
                                                           "controller.recovery_duration": 0.0,
                                                           "sim.duration": 0.8})
    a, b = simulate(sc, engine="numpy"), simulate(sc, engine="compiled")
    assert a.saturated.any()  # the allocation did change commands: the check below covers it
    assert np.max(np.abs(a.state[:, :, 6:9] - b.state[:, :, 6:9])) < 1e-9
    assert np.max(np.abs(a.rotor_command - b.rotor_command)) < 1e-7
    assert np.all(a.rotor_command >= LO) and np.all(a.rotor_command <= HI)


def test_an_unknown_allocation_is_refused_naming_the_choices():
    with pytest.raises(ScenarioError, match=r"controller.allocation: expected one of priority, clip, got 'qp'"):
        Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"controller.allocation": "qp"})
