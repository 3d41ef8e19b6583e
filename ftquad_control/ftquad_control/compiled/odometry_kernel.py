"""Compiled twin of the odometry round trip: a 12-state as the path follower node reads it from its message.

The plant node encodes each state as nav_msgs/Odometry (``ftquad_msgs_py.cdr.odometry_bytes``: attitude as a
quaternion, velocity in the body frame) and the follower decodes it (``converters.state_from_odometry``, yaw
unwrapped next to the previous one). That moves the attitude and velocity by a few ulp, which the recovery
controller's ill-conditioned plan amplifies; so with the recovery phase the closed loop passes every state
through this round trip, with the same scalar operations in the same order (libm's trigonometry, IEEE
arithmetic, no fused multiply-add), and lockstep ROS equals the headless run bit for bit. Near gimbal lock
(|θ| within 1.4e-3 rad of π/2, a tumbling vehicle) the converters' branch uses CPython's math.hypot, which
libm's may differ from by an ulp there.
"""

from __future__ import annotations

import math

import numpy as np

from ._numba import kernel

__all__ = ["as_received"]


@kernel
def _remainder(x, y):
    """IEEE 754 remainder of x by y > 0 (CPython's math.remainder; exact, so any correct algorithm agrees)."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return math.nan if not math.isnan(y) or math.isnan(x) else y
    absx, absy = abs(x), abs(y)
    m = np.fmod(absx, absy)
    c = absy - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:  # half way: the even quotient
        r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
    return math.copysign(1.0, x) * r


@kernel
def _rotate(phi, theta, psi, v0, v1, v2, transpose, out, offset):
    """out[offset:offset + 3] = R v, or Rᵀ v (converters._rotate)."""
    c1, s1 = math.cos(phi), math.sin(phi)
    c2, s2 = math.cos(theta), math.sin(theta)
    c3, s3 = math.cos(psi), math.sin(psi)
    r00, r01, r02 = c2 * c3, s1 * s2 * c3 - c1 * s3, c1 * s2 * c3 + s1 * s3
    r10, r11, r12 = c2 * s3, s1 * s2 * s3 + c1 * c3, c1 * s2 * s3 - s1 * c3
    r20, r21, r22 = -s2, s1 * c2, c1 * c2
    if transpose:
        out[offset] = r00 * v0 + r10 * v1 + r20 * v2
        out[offset + 1] = r01 * v0 + r11 * v1 + r21 * v2
        out[offset + 2] = r02 * v0 + r12 * v1 + r22 * v2
    else:
        out[offset] = r00 * v0 + r01 * v1 + r02 * v2
        out[offset + 1] = r10 * v0 + r11 * v1 + r12 * v2
        out[offset + 2] = r20 * v0 + r21 * v1 + r22 * v2


@kernel
def as_received(x, yaw_reference, body):
    """The state x (12,) replaced in place by its odometry round trip, yaw unwrapped next to yaw_reference
    (rad, NaN: none); ``body`` (≥ 3,) is scratch. A state that is not finite is left as it is (the message
    cannot carry it; headless._as_received does the same). Returns the next yaw reference: the yaw the
    follower saw where it is finite (headless.simulate's yaw_reference)."""
    # the runner's next reference is the yaw the follower saw, where it is finite
    unchanged = x[2] if math.isfinite(x[2]) else yaw_reference
    for j in range(12):
        if not math.isfinite(x[j]):
            return unchanged
    # converters.quaternion_from_euler
    phi, theta, psi = x[0], x[1], x[2]
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    qw = cr * cp * cy + sr * sp * sy
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    if qw < 0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    _rotate(phi, theta, psi, x[9], x[10], x[11], True, body, 0)
    # converters.euler_from_quaternion
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    if not math.isfinite(n2) or abs(n2 - 1.0) > 1e-6:
        return unchanged  # ConversionError in the node: the state passes as it is
    s = 1.0 / math.sqrt(n2)
    qx, qy, qz, qw = qx * s, qy * s, qz * s, qw * s
    sin_theta = 2 * (qw * qy - qz * qx)
    if abs(sin_theta) < 1 - 1e-6:
        phi = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        theta = math.asin(sin_theta)
        psi = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    else:
        diff = 2 * math.atan2(qx - qz, qw + qy)
        total = 2 * math.atan2(qx + qz, qw - qy)
        theta = 2 * math.atan2(math.hypot(qw + qy, qx - qz), math.hypot(qw - qy, qx + qz)) - math.pi / 2
        phi = _remainder((total + diff) / 2, 2 * math.pi)
        psi = _remainder((total - diff) / 2, 2 * math.pi)
    if math.isfinite(yaw_reference):
        psi = yaw_reference + _remainder(psi - yaw_reference, 2 * math.pi)
    x[0], x[1], x[2] = phi, theta, psi
    _rotate(phi, theta, psi, body[0], body[1], body[2], False, x, 9)
    return psi
