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
from .follower_kernel import FollowerData, FollowerState, follower_step, law_batch, new_command_record
from .law_kernel import LawRecord, law_data, new_record

__all__ = ["CompiledLaw", "CompiledFollowerCore", "linearization_from_record"]


def linearization_from_record(rec: LawRecord, idx, nominal: bool, input_names: tuple[str, ...],
                              solved: bool = True) -> Linearization:
    """The Linearization of the states ``idx`` (index array or slice) of a kernel record; its status
    includes what the solve found (as after ``control``) when ``solved``, else as ``linearize``."""
    m = 4 if nominal else 3
    xi = rec.xi[idx]
    n = xi.shape[0]
    empty = np.zeros((n, 0))
    return Linearization(
        xi=xi,
        eta=rec.eta[idx],
        zeta=rec.zeta[idx] if nominal else empty,
        mu=empty if nominal else rec.mu[idx],
        mu_dot=empty if nominal else rec.mu_dot[idx],
        drift=rec.drift[idx, :m],
        decoupling=rec.decoupling[idx, :m, :m],
        det=rec.det[idx],
        input_names=input_names,
        lam=rec.lam[idx],
        tube_margin=rec.tube_margin[idx],
        distance=rec.distance[idx],
        status=(rec.status if solved else rec.lin_status)[idx],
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

    def _run(self, x: np.ndarray, lam_guess) -> tuple[LawRecord, int]:
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, dtype=float)))
        n = x.shape[0]
        if lam_guess is None:
            guess = np.full(n, np.nan)
        else:
            guess = np.ascontiguousarray(np.broadcast_to(np.asarray(lam_guess, dtype=float), (n,)))
        rec = new_record(n)
        law_batch(self.data, self.mode, x, guess, rec)
        return rec, n

    def linearize(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> Linearization:
        rec, _ = self._run(x, lam_guess)
        return linearization_from_record(rec, slice(None), self.mode == 0, self.input_names, solved=False)

    def control(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> LawOutput:
        rec, _ = self._run(x, lam_guess)
        m = 4 if self.mode == 0 else 3
        lin = linearization_from_record(rec, slice(None), self.mode == 0, self.input_names)
        return LawOutput(inputs=rec.inputs[:, :m], wrench=rec.wrench, rotor_thrusts=rec.rotor_thrusts,
                         linearization=lin)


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
        """Run the kernel on the follower's state arrays (updated in place); returns the
        (command record, law record) of the N vehicles."""
        measured = np.ascontiguousarray(np.atleast_2d(np.asarray(state, dtype=float)))
        follower.thrust = np.ascontiguousarray(follower.thrust, dtype=float)
        follower.thrust_rate = np.ascontiguousarray(follower.thrust_rate, dtype=float)
        follower.mode = np.ascontiguousarray(follower.mode, dtype=np.int64)
        follower.lam = np.ascontiguousarray(follower.lam, dtype=float)
        fs = FollowerState(follower.thrust, follower.thrust_rate, follower.mode, follower.lam)
        n = measured.shape[0]
        rec = new_record(n)
        cmd = new_command_record(n)
        follower_step(self.data, measured, fs, rec, cmd)
        return cmd, rec

    def linearizations(self, rec: LawRecord, mode: np.ndarray) -> dict[int, tuple[np.ndarray, Linearization]]:
        out = {}
        for m in np.unique(mode):
            idx = np.flatnonzero(mode == m)
            out[int(m)] = (idx, linearization_from_record(rec, idx, m == 0, self.input_names[int(m)]))
        return out
