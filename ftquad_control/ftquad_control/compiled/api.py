"""Python face of the compiled engine: the laws and the follower behind the reference APIs.

:class:`CompiledLaw` wraps a :class:`~ftquad_control.laws.nominal_law.NominalLaw` or
:class:`~ftquad_control.laws.three_rotor_law.ThreeRotorLaw` and returns the same
:class:`~ftquad_control.laws.transverse_feedback.Linearization` / ``LawOutput``;
:class:`CompiledFollowerCore` is what :class:`~ftquad_control.follower.path_follower.PathFollower` runs when
its engine is ``"compiled"``.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping

import numpy as np

from ftquad_control.laws.transverse_feedback import LawOutput, Linearization

from . import layout as L
from .follower_kernel import ALLOCATION_CODES, follower_step, law_batch
from .law_kernel import law_data, scratch_rows

__all__ = ["CompiledLaw", "CompiledFollowerCore", "linearization_from_record"]


# Index expressions of the record fields (built once: a slice object per call costs as much as the view).
_XI, _ETA, _ZETA = np.s_[:, L.R_XI:L.R_XI + 8], np.s_[:, L.R_ETA:L.R_ETA + 4], np.s_[:, L.R_ZETA:L.R_ZETA + 2]
_MU, _MU_DOT = np.s_[:, L.R_MU:L.R_MU + 2], np.s_[:, L.R_MU_DOT:L.R_MU_DOT + 2]
_DRIFT = {True: np.s_[:, L.R_DRIFT:L.R_DRIFT + 4], False: np.s_[:, L.R_DRIFT:L.R_DRIFT + 3]}
_D, _DET, _LAM = np.s_[:, L.R_D:L.R_D + 16], np.s_[:, L.R_DET], np.s_[:, L.R_LAM]
_TUBE, _DIST = np.s_[:, L.R_TUBE], np.s_[:, L.R_DIST]
_INPUTS = {True: np.s_[:, L.R_INPUTS:L.R_INPUTS + 4], False: np.s_[:, L.R_INPUTS:L.R_INPUTS + 3]}
_WRENCH, _THRUSTS = np.s_[:, L.R_WRENCH:L.R_WRENCH + 4], np.s_[:, L.R_THRUSTS:L.R_THRUSTS + 4]
_REF = np.s_[:, L.R_REF:L.R_REF + 15]
_SQUARE = {True: np.s_[:, :4, :4], False: np.s_[:, :3, :3]}


def linearization_from_record(rec: np.ndarray, status: np.ndarray, nominal: bool, input_names: tuple[str, ...],
                              solved: bool = True, coning: bool = False) -> Linearization:
    """The Linearization of kernel records rec (n, RECORD_SIZE) and status (n, 2), as views of rec; its
    status includes what the solve found (as after ``control``) when ``solved``, else that of ``linearize``."""
    n = rec.shape[0]
    empty = np.zeros((n, 0))
    return Linearization(
        xi=rec[_XI].reshape(n, 2, 4),
        eta=rec[_ETA],
        zeta=rec[_ZETA] if nominal else empty,
        mu=empty if nominal else rec[_MU],
        mu_dot=empty if nominal else rec[_MU_DOT],
        drift=rec[_DRIFT[nominal]],
        decoupling=rec[_D].reshape(n, 4, 4)[_SQUARE[nominal]],
        det=rec[_DET],
        input_names=input_names,
        lam=rec[_LAM],
        tube_margin=rec[_TUBE],
        distance=rec[_DIST],
        status=status[:, L.ST_STATUS if solved else L.ST_LINEARIZED],
        reference=rec[_REF].reshape(n, 3, 5) if coning and not nominal else None,
    )


class _Linearizations(Mapping):
    """A step's ``FollowerCommand.linearizations`` (mode → (indices, Linearization)), built from the
    kernel's records when first read: the follower node never reads them, and building the views
    every control tick was a few per cent of one (session 14). The records are this step's own
    arrays, so what is read later is this step's."""

    __slots__ = ("_args", "_built")

    def __init__(self, core: CompiledFollowerCore, rec: np.ndarray, status: np.ndarray, mode: np.ndarray):
        self._args = (core, rec, status, mode)
        self._built: dict | None = None

    def _dict(self) -> dict:
        if self._built is None:
            core, rec, status, mode = self._args
            self._built = core.linearizations(rec, status, mode)
        return self._built

    def __getitem__(self, mode: int):
        return self._dict()[mode]

    def __iter__(self) -> Iterator[int]:
        return iter(self._dict())

    def __len__(self) -> int:
        return len(self._dict())

    def __repr__(self) -> str:
        return repr(self._dict())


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
        self.coning = getattr(law, "coning", None)
        self.data = law_data(law.vehicle, law.path, law.speed, law.gains, law.limits, self.coning)
        self._local = threading.local()

    def _run(self, x: np.ndarray, lam_guess) -> tuple[np.ndarray, np.ndarray]:
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64 and x.ndim == 2 and x.flags.c_contiguous):
            x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, dtype=float)))
        n = x.shape[0]
        if x.shape[1] != 14:
            raise ValueError(f"x: expected extended states of 14 entries, got shape {x.shape}")
        if lam_guess is None:
            guess = np.full(n, np.nan)
        elif isinstance(lam_guess, np.ndarray) and lam_guess.dtype == np.float64 and lam_guess.shape == (n,):
            guess = np.ascontiguousarray(lam_guess)
        else:
            guess = np.ascontiguousarray(np.broadcast_to(np.asarray(lam_guess, dtype=float), (n,)))
        rec = np.empty((n, L.RECORD_SIZE))
        status = np.empty((n, 2), dtype=np.int64)
        d = self.data
        law_batch(d.params, d.info, d.code, d.value, d.modes, d.arc, d.guess, self.mode, x, guess, rec, status,
                  self._scratch())
        return rec, status

    @property
    def _coning_on(self) -> bool:
        return self.coning is not None and self.coning.enabled

    def _scratch(self) -> np.ndarray:
        """This thread's scratch array (the kernel writes it; threads must not share one)."""
        W = getattr(self._local, "W", None)
        if W is None:
            W = self._local.W = np.zeros((scratch_rows(self.data), L.SCRATCH_WIDTH))
        return W

    def linearize(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> Linearization:
        rec, status = self._run(x, lam_guess)
        return linearization_from_record(rec, status, self.mode == 0, self.input_names, solved=False,
                                         coning=self._coning_on)

    def control(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> LawOutput:
        rec, status = self._run(x, lam_guess)
        nominal = self.mode == 0
        lin = linearization_from_record(rec, status, nominal, self.input_names, coning=self._coning_on)
        return LawOutput(inputs=rec[_INPUTS[nominal]], wrench=rec[_WRENCH], rotor_thrusts=rec[_THRUSTS],
                         linearization=lin)


# FollowerCommand fields in the command record.
_ROTORS, _CWRENCH = np.s_[:, L.C_ROTORS:L.C_ROTORS + 4], np.s_[:, L.C_WRENCH:L.C_WRENCH + 4]
_CINPUTS, _SATURATED = np.s_[:, L.C_INPUTS:L.C_INPUTS + 4], np.s_[:, L.C_SATURATED:L.C_SATURATED + 4]
_CDIST, _CSPEED, _CARC = np.s_[:, L.C_DIST], np.s_[:, L.C_SPEED], np.s_[:, L.C_ARC]
_CYAW, _CDET = np.s_[:, L.C_YAW_RATE], np.s_[:, L.C_DET]


class CompiledFollowerCore:
    """The compiled step of a PathFollower (its laws, period and rotor limits as kernel data)."""

    def __init__(self, follower):
        law = follower.laws[0]
        self.coning_on = follower.coning.enabled
        self.data = law_data(law.vehicle, law.path, law.speed, law.gains, law.limits, follower.coning)
        self.period = float(follower.period)
        self.thrust_min = float(follower.rotors.thrust_min)
        self.thrust_max = float(follower.rotors.thrust_max)
        self.lead = float(follower.lead)
        self.lead_alpha = float(follower.lead_alpha)
        self.allocation = ALLOCATION_CODES[follower.allocation]
        self.position_gain = float(follower.position_gain)
        self.input_names = {mode: law.input_names for mode, law in follower.laws.items()}
        self._local = threading.local()
        self._compile()

    def _compile(self) -> None:
        """Compile (or load from numba's cache) the kernel now, on dummy copies of the state, so the
        first control step of a node is not the one that waits for it."""
        d = self.data
        one = np.zeros(1)
        follower_step(d.params, d.info, d.code, d.value, d.modes, d.arc, d.guess, self.period, self.thrust_min,
                      self.thrust_max, self.lead, self.lead_alpha, self.allocation, self.position_gain,
                      np.zeros((1, 12)), one + d.params[L.HOVER], one.copy(), np.zeros(1, dtype=np.int64),
                      np.full(1, np.nan), np.full((1, 4), np.nan), np.zeros((1, 4)), np.full((1, 3), np.nan),
                      np.zeros((1, 3)), np.empty((1, L.RECORD_SIZE)), np.empty((1, 2), dtype=np.int64),
                      np.empty((1, L.COMMAND_SIZE)), self._scratch())

    def _scratch(self) -> np.ndarray:
        W = getattr(self._local, "W", None)
        if W is None:
            W = self._local.W = np.zeros((scratch_rows(self.data), L.SCRATCH_WIDTH))
        return W

    @staticmethod
    def _own(follower, name: str, dtype) -> np.ndarray:
        """The follower's state array as the kernel needs it (C-contiguous, right dtype), in place."""
        value = getattr(follower, name)
        if not (isinstance(value, np.ndarray) and value.dtype == dtype and value.flags.c_contiguous
                and value.flags.writeable):
            value = np.array(value, dtype=dtype)
            setattr(follower, name, value)
        return value

    def step(self, follower, state: np.ndarray):
        """PathFollower.step on the kernel: the FollowerCommand of the follower's N vehicles; the
        follower's thrust, thrust_rate and lam arrays are advanced in place."""
        from ftquad_control.follower.command import FollowerCommand

        measured = state
        if not (isinstance(state, np.ndarray) and state.dtype == np.float64 and state.flags.c_contiguous
                and state.ndim == 2):
            measured = np.ascontiguousarray(np.atleast_2d(np.asarray(state, dtype=float)))
        n = follower.thrust.shape[0]
        if measured.shape != (n, 12):
            raise ValueError(f"measured state: expected shape ({n}, 12) for {n} vehicles, got {np.shape(state)}")
        thrust, rate = self._own(follower, "thrust", np.float64), self._own(follower, "thrust_rate", np.float64)
        mode, lam = self._own(follower, "mode", np.int64), self._own(follower, "lam", np.float64)
        prev = self._own(follower, "thrust_prev", np.float64)
        step = self._own(follower, "thrust_step", np.float64)
        position = self._own(follower, "position_estimate", np.float64)
        velocity = self._own(follower, "velocity_previous", np.float64)
        rec = np.empty((n, L.RECORD_SIZE))
        status = np.empty((n, 2), dtype=np.int64)
        cmd = np.empty((n, L.COMMAND_SIZE))
        d = self.data
        follower_step(d.params, d.info, d.code, d.value, d.modes, d.arc, d.guess, self.period, self.thrust_min,
                      self.thrust_max, self.lead, self.lead_alpha, self.allocation, self.position_gain, measured,
                      thrust, rate, mode, lam, prev, step, position, velocity, rec, status, cmd, self._scratch())
        modes = mode.copy()
        return FollowerCommand(
            rotor_thrusts=cmd[_ROTORS],
            wrench=cmd[_CWRENCH],
            inputs=cmd[_CINPUTS],
            mode=modes,
            status=status[:, L.ST_STATUS],
            saturated=cmd[_SATURATED] != 0.0,
            distance=cmd[_CDIST],
            speed=cmd[_CSPEED],
            arc_length=cmd[_CARC],
            yaw_rate=cmd[_CYAW],
            det=cmd[_CDET],
            linearizations=_Linearizations(self, rec, status, modes),
        )

    def linearizations(self, rec: np.ndarray, status: np.ndarray, mode: np.ndarray) -> dict:
        """mode → (indices, Linearization), as FollowerCommand.linearizations."""
        first = int(mode[0])
        if mode.shape[0] == 1 or np.all(mode == first):  # the usual case: one law for every vehicle
            lin = linearization_from_record(rec, status, first == 0, self.input_names[first], coning=self.coning_on)
            return {first: (np.arange(mode.shape[0]), lin)}
        out = {}
        for m in np.unique(mode):
            idx = np.flatnonzero(mode == m)
            out[int(m)] = (idx, linearization_from_record(rec[idx], status[idx], m == 0, self.input_names[int(m)],
                                                          coning=self.coning_on))
        return out
