"""Python face of the compiled engine: the laws and the follower behind the reference APIs.

:class:`CompiledLaw` wraps a :class:`~ftquad_control.nominal_law.NominalLaw` or
:class:`~ftquad_control.three_rotor_law.ThreeRotorLaw` and returns the same
:class:`~ftquad_control.transverse_feedback.Linearization` / ``LawOutput``;
:class:`CompiledFollowerCore` is what :class:`~ftquad_control.path_follower.PathFollower` runs when
its engine is ``"compiled"``.
"""

from __future__ import annotations

import numpy as np

from ..transverse_feedback import LawOutput, Linearization
from . import layout as L
from .follower_kernel import FollowerData, follower_step, law_batch
from .law_kernel import law_data

__all__ = ["CompiledLaw", "CompiledFollowerCore", "linearization_from_record"]


def linearization_from_record(rec: np.ndarray, status: np.ndarray, nominal: bool, input_names: tuple[str, ...],
                              solved: bool = True) -> Linearization:
    """The Linearization of kernel records rec (n, RECORD_SIZE) and status (n, 2); its status includes
    what the solve found (as after ``control``) when ``solved``, else it is that of ``linearize``."""
    m = 4 if nominal else 3
    n = rec.shape[0]
    empty = np.zeros((n, 0))
    return Linearization(
        xi=rec[:, L.R_XI:L.R_XI + 8].reshape(n, 2, 4),
        eta=rec[:, L.R_ETA:L.R_ETA + 4],
        zeta=rec[:, L.R_ZETA:L.R_ZETA + 2] if nominal else empty,
        mu=empty if nominal else rec[:, L.R_MU:L.R_MU + 2],
        mu_dot=empty if nominal else rec[:, L.R_MU_DOT:L.R_MU_DOT + 2],
        drift=rec[:, L.R_DRIFT:L.R_DRIFT + m],
        decoupling=rec[:, L.R_D:L.R_D + 16].reshape(n, 4, 4)[:, :m, :m],
        det=rec[:, L.R_DET],
        input_names=input_names,
        lam=rec[:, L.R_LAM],
        tube_margin=rec[:, L.R_TUBE],
        distance=rec[:, L.R_DIST],
        status=status[:, L.ST_STATUS if solved else L.ST_LINEARIZED].copy(),
    )


class CompiledLaw:
    """A law evaluated by the compiled kernel: same ``linearize``/``control`` results as ``law``.

    Args:
        law: a NominalLaw or ThreeRotorLaw (its vehicle, path, speed, gains and limits are used).
    Raises TapeError if the path or speed profile has an expression node the kernels do not support.
    """

    def __init__(self, law):
        self.reference = law
        self.vehicle, self.path, self.speed, self.gains = law.vehicle, law.path, law.speed, law.gains
        self.limits = law.limits
        self.torque_map = law.torque_map
        self.failed_rotor = law.failed_rotor
        self.input_names = law.input_names
        self.mode = 0 if law.failed_rotor is None else int(law.failed_rotor)
        if self.mode:
            self.mu2_normal = law.mu2_normal
        self.data = law_data(law.vehicle, law.path, law.speed, law.gains, law.limits)

    def _run(self, x: np.ndarray, lam_guess) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, dtype=float)))
        n = x.shape[0]
        if lam_guess is None:
            guess = np.full(n, np.nan)
        else:
            guess = np.ascontiguousarray(np.broadcast_to(np.asarray(lam_guess, dtype=float), (n,)))
        rec = np.empty((n, L.RECORD_SIZE))
        status = np.empty((n, 2), dtype=np.int64)
        law_batch(self.data, self.mode, x, guess, rec, status)
        return rec, status

    def linearize(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> Linearization:
        rec, status = self._run(x, lam_guess)
        return linearization_from_record(rec, status, self.mode == 0, self.input_names, solved=False)

    def control(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> LawOutput:
        rec, status = self._run(x, lam_guess)
        m = 4 if self.mode == 0 else 3
        lin = linearization_from_record(rec, status, self.mode == 0, self.input_names)
        return LawOutput(
            inputs=rec[:, L.R_INPUTS:L.R_INPUTS + m],
            wrench=rec[:, L.R_WRENCH:L.R_WRENCH + 4],
            rotor_thrusts=rec[:, L.R_THRUSTS:L.R_THRUSTS + 4],
            linearization=lin,
        )


class CompiledFollowerCore:
    """The compiled step of a PathFollower (its laws, period and rotor limits as kernel data)."""

    def __init__(self, follower):
        law = follower.laws[0]
        self.data = FollowerData(
            law=law_data(law.vehicle, law.path, law.speed, law.gains, law.limits),
            period=float(follower.period),
            thrust_min=float(follower.rotors.thrust_min),
            thrust_max=float(follower.rotors.thrust_max),
        )
        self.input_names = {mode: law.input_names for mode, law in follower.laws.items()}

    def step(self, follower, state: np.ndarray):
        """PathFollower.step on the kernel: the FollowerCommand of the follower's N vehicles; the
        follower's thrust, thrust_rate and lam arrays are advanced in place."""
        from ..path_follower import FollowerCommand

        measured = np.ascontiguousarray(np.atleast_2d(np.asarray(state, dtype=float)))
        n = follower.size
        if measured.shape != (n, 12):
            raise ValueError(f"measured state: expected shape ({n}, 12) for {n} vehicles, got {np.shape(state)}")
        fstate = np.empty((n, 4))
        fstate[:, L.F_THRUST] = follower.thrust
        fstate[:, L.F_RATE] = follower.thrust_rate
        fstate[:, L.F_MODE] = follower.mode
        fstate[:, L.F_LAM] = follower.lam
        rec = np.empty((n, L.RECORD_SIZE))
        status = np.empty((n, 2), dtype=np.int64)
        cmd = np.empty((n, L.COMMAND_SIZE))
        follower_step(self.data, measured, fstate, rec, status, cmd)
        follower.thrust[:] = fstate[:, L.F_THRUST]
        follower.thrust_rate[:] = fstate[:, L.F_RATE]
        follower.lam[:] = fstate[:, L.F_LAM]
        mode = follower.mode.copy()
        return FollowerCommand(
            rotor_thrusts=cmd[:, L.C_ROTORS:L.C_ROTORS + 4],
            wrench=cmd[:, L.C_WRENCH:L.C_WRENCH + 4],
            inputs=cmd[:, L.C_INPUTS:L.C_INPUTS + 4],
            mode=mode,
            status=status[:, L.ST_STATUS].copy(),
            saturated=cmd[:, L.C_SATURATED:L.C_SATURATED + 4] != 0.0,
            distance=cmd[:, L.C_DIST],
            speed=cmd[:, L.C_SPEED],
            arc_length=cmd[:, L.C_ARC],
            yaw_rate=cmd[:, L.C_YAW_RATE],
            det=cmd[:, L.C_DET],
            linearizations=self.linearizations(rec, status, mode),
        )

    def linearizations(self, rec: np.ndarray, status: np.ndarray, mode: np.ndarray) -> dict:
        """mode → (indices, Linearization), as FollowerCommand.linearizations."""
        out = {}
        for m in np.unique(mode):
            idx = np.flatnonzero(mode == m)
            out[int(m)] = (idx, linearization_from_record(rec[idx], status[idx], m == 0, self.input_names[int(m)]))
        return out
