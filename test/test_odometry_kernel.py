"""The compiled odometry round trip (compiled/odometry_kernel.as_received) is the one the path follower node
does (cdr.odometry_bytes, then converters.state_from_odometry with the yaw unwrapped), bit for bit, so a
headless run with the recovery phase equals lockstep ROS exactly."""

from __future__ import annotations

import math

import numpy as np
from ftquad_control.compiled.odometry_kernel import _remainder, as_received
from ftquad_control.headless import _as_received
from hypothesis import given, settings
from hypothesis import strategies as st

finite = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-7.0, 7.0, allow_nan=False)


def _compiled(x: np.ndarray, reference: float) -> tuple[np.ndarray, float]:
    out = np.array(x, dtype=float)
    return out, as_received(out, reference, np.empty(3))


@settings(max_examples=300, deadline=None)
@given(st.tuples(angle, st.floats(-1.55, 1.55), st.floats(-40.0, 40.0)), st.lists(finite, min_size=9, max_size=9),
       st.floats(-40.0, 40.0) | st.just(math.nan))
def test_the_compiled_round_trip_is_the_nodes_bit_for_bit(attitude, rest, reference):
    x = np.array([*attitude, *rest])
    want = _as_received(x[None], np.array([reference]))[0]
    got, next_reference = _compiled(x, reference)
    assert got.tobytes() == want.tobytes(), (x, reference, got - want)
    assert next_reference == want[2]


def test_it_moves_the_state_by_a_few_ulp_and_unwraps_the_yaw():
    rng = np.random.default_rng(3)
    moved = 0
    for _ in range(200):
        x = rng.normal(size=12)
        x[:2] = rng.uniform(-1.5, 1.5, 2)  # the Euler angles' own range (|φ| < π, |θ| < π/2)
        x[2] += 40.0  # a vehicle that has spun for a while
        got, _ = _compiled(x, x[2] + 0.1)
        assert np.allclose(got, x, rtol=1e-13, atol=1e-13)
        moved += not np.array_equal(got, x)
    assert moved > 50  # the round trip is not the identity: that is why the loop repeats it


def test_a_state_the_message_cannot_carry_passes_as_it_is():
    x = np.array([0.1, 0.2, 0.3, 0, 0, 0, np.nan, 0, 0, 0, 0, 0])
    got, reference = _compiled(x, 5.0)
    assert np.array_equal(got, x, equal_nan=True) and reference == 0.3
    want = _as_received(x[None], np.array([5.0]))[0]
    assert np.array_equal(got, want, equal_nan=True)


@given(st.floats(-1e6, 1e6, allow_nan=False), st.floats(1e-3, 1e3))
def test_the_remainder_is_ieee(x, y):
    assert _remainder(x, y) == math.remainder(x, y)
