"""Plain-Python records carried as ``diagnostic_msgs/DiagnosticArray`` key-values (no rclpy here).

Each record is a dataclass; :mod:`ftquad_msgs_py.converters` writes it as one ``DiagnosticStatus``
whose ``values`` are its fields (floats with ``repr``, so they parse back bit-exactly; ``None`` as
``none``; tuples comma-separated) and whose header stamp is ``stamp_ns``. Times are sim time, s.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "OK",
    "WARN",
    "ERROR",
    "STALE",
    "RotorHealthRecord",
    "DiagnosisRecord",
    "FaultStatusRecord",
    "ControllerStatusRecord",
    "SimStatusRecord",
    "RECORD_TYPES",
]

# DiagnosticStatus levels (diagnostic_msgs/DiagnosticStatus constants).
OK, WARN, ERROR, STALE = 0, 1, 2, 3


def _rotor(i: int) -> str:
    return f"M{i}" if i else "none"


def _fmt(value: float | None, unit: str) -> str:
    return "—" if value is None else f"{value:.4g} {unit}".rstrip()


@dataclass(frozen=True)
class RotorHealthRecord:
    """Injected rotor health (simulation truth), fault manager → plant, once per tick.

    Attributes:
        stamp_ns: sim time of the tick from which this health applies, ns (sent once tick k − 1's
            odometry is in).
        health: (m1, m2, m3, m4) in [0, 1]: 1 healthy, 0 total loss.
    """

    stamp_ns: int
    health: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)

    NAME = "ftquad/rotor_health"

    def level(self) -> int:
        if any(h == 0 for h in self.health):
            return ERROR
        return OK if all(h >= 1 for h in self.health) else WARN

    def summary(self) -> str:
        bad = [f"M{i + 1} {h:.3g}" for i, h in enumerate(self.health) if not h >= 1]
        return "all rotors healthy" if not bad else "degraded: " + ", ".join(bad)


@dataclass(frozen=True)
class DiagnosisRecord:
    """The diagnoser's per-tick output: what the vehicle knows (never the injected truth).

    Attributes:
        stamp_ns: the tick this report is in force at, ns: the fault manager sets tick k+1's from
            tick k's odometry (the evidence fields are that state's; tick 0's has none).
        announced_rotor: rotor the controller must treat as failed (0: none).
        announced_time: when it was announced, s (None before).
        announce_mode: "injected" (announce at injection + delay) or "diagnosed" (the detector).
        best_rotor: rotor whose loss signature best explains the residual now (0: none).
        loss_estimate: estimated lost fraction of best_rotor's thrust (1 − health) now.
        match: fraction of the residual's energy the best signature explains, [0, 1].
        significance: residual along the signature in noise standard deviations.
        persistence: consecutive ticks the detection condition has held for best_rotor.
    """

    stamp_ns: int
    announced_rotor: int = 0
    announced_time: float | None = None
    announce_mode: str = "injected"
    best_rotor: int = 0
    loss_estimate: float = 0.0
    match: float = 0.0
    significance: float = 0.0
    persistence: int = 0

    NAME = "ftquad/diagnosis"

    def level(self) -> int:
        return ERROR if self.announced_rotor else OK

    def summary(self) -> str:
        if self.announced_rotor:
            return f"{_rotor(self.announced_rotor)} failed (announced at {_fmt(self.announced_time, 's')})"
        return "no fault announced"


@dataclass(frozen=True)
class FaultStatusRecord:
    """The latched fault status: injected truth next to what was detected and announced.

    Attributes:
        stamp_ns: sim time of the last change, ns.
        announce_mode: "injected" or "diagnosed".
        injected_rotor, injected_health, injected_time: the injected fault (0 / 1.0 / None: none).
        detected_rotor, detected_time: the detector's decision (0 / None: nothing detected).
        detection_latency: detected_time − injected_time, s.
        announced_rotor, announced_time: what the controller was told, and when.
        recovered_time: when health was restored (None: not recovered).
        evidence_loss, evidence_match, evidence_significance: the detector's values at detection.
        evidence_residual: body-rate residual over the window at detection, rad/s (p, q, r).
        false_alarms: detections of a rotor that was not injected (count).
    """

    stamp_ns: int
    announce_mode: str = "injected"
    injected_rotor: int = 0
    injected_health: float = 1.0
    injected_time: float | None = None
    detected_rotor: int = 0
    detected_time: float | None = None
    detection_latency: float | None = None
    announced_rotor: int = 0
    announced_time: float | None = None
    recovered_time: float | None = None
    evidence_loss: float | None = None
    evidence_match: float | None = None
    evidence_significance: float | None = None
    evidence_residual: tuple[float, ...] = ()
    false_alarms: int = 0

    NAME = "ftquad/fault_status"

    def level(self) -> int:
        if self.false_alarms:
            return ERROR
        if self.announced_rotor or self.injected_rotor:
            return WARN
        return OK

    def summary(self) -> str:
        parts = []
        if self.injected_rotor:
            parts.append(f"injected {_rotor(self.injected_rotor)} health {_fmt(self.injected_health, '')} "
                         f"at {_fmt(self.injected_time, 's')}")
        if self.detected_rotor:
            parts.append(f"detected {_rotor(self.detected_rotor)} at {_fmt(self.detected_time, 's')} "
                         f"(latency {_fmt(self.detection_latency, 's')})")
        if self.announced_rotor:
            parts.append(f"announced {_rotor(self.announced_rotor)} at {_fmt(self.announced_time, 's')}")
        if self.recovered_time is not None:
            parts.append(f"recovered at {_fmt(self.recovered_time, 's')}")
        if self.false_alarms:
            parts.append(f"{self.false_alarms} false alarm(s)")
        return "; ".join(parts) if parts else "no fault"


@dataclass(frozen=True)
class ControllerStatusRecord:
    """The path follower's per-command status.

    Attributes:
        stamp_ns: stamp of the state answered, ns.
        mode: 0 nominal law, i = three-rotor law for failed rotor Mi.
        law_status: LawStatus flags of the active law (0 ok).
        transversal_error: |y − σ(λ*)|, m.
        speed: speed along the path dπ/dt, m/s.
        arc_length: π, m.
        lam: closest-point parameter λ* of the path (NaN when the projection failed).
        yaw_rate: ψ̇, rad/s.
        det: det D of the active law's decoupling matrix.
        saturated: which rotor commands were clipped to the limits (m1..m4).
        holding: True when the command is a safe hold (stale state or singular linearization)
            instead of the law's output.
        note: human-readable reason when something is wrong ("" otherwise).
    """

    stamp_ns: int
    mode: int = 0
    law_status: int = 0
    transversal_error: float = 0.0
    speed: float = 0.0
    arc_length: float = 0.0
    lam: float = 0.0
    yaw_rate: float = 0.0
    det: float = 0.0
    saturated: tuple[bool, ...] = (False, False, False, False)
    holding: bool = False
    note: str = ""

    NAME = "ftquad/controller_status"

    def level(self) -> int:
        return ERROR if self.holding else (WARN if self.law_status or any(self.saturated) else OK)

    def summary(self) -> str:
        law = "nominal law" if self.mode == 0 else f"three-rotor law (M{self.mode} failed)"
        return f"{law}; {self.note}" if self.note else law


@dataclass(frozen=True)
class SimStatusRecord:
    """The plant simulator's run status (latched).

    Attributes:
        stamp_ns: current sim time, ns.
        state: "waiting" (for peers), "running" or "ended".
        reason: why the run ended (RunEnd label or "lockstep_timeout"), "" while running.
        detail: human sentence about the reason.
        tick: control ticks completed.
        sim_time: s.
        wall_time: s since the first tick.
        real_time_factor: sim_time / wall_time.
        lockstep: lockstep (True) or paced (False).
        late_commands: plant steps taken without the rotor command for their tick (the last
            command held instead); always 0 in lockstep, where a tick waits for its command.
        max_lag: paced: the largest lag of a step behind its due time on the wall clock, s (a
            tick waits up to the plant's MAX_LAG for its command); 0 in lockstep.
    """

    stamp_ns: int
    state: str = "waiting"
    reason: str = ""
    detail: str = ""
    tick: int = 0
    sim_time: float = 0.0
    wall_time: float = 0.0
    real_time_factor: float = 0.0
    lockstep: bool = True
    late_commands: int = 0
    max_lag: float = 0.0

    NAME = "ftquad/sim_status"
    #: Keys added after the first release: a message from an older plant (or an older bag) lacks
    #: them and still counts as complete; the field keeps its default.
    ADDED_KEYS = frozenset({"late_commands", "max_lag"})

    def level(self) -> int:
        if self.state == "ended" and self.reason not in ("completed", ""):
            return ERROR
        return OK

    def summary(self) -> str:
        if self.state == "ended":
            return f"ended ({self.reason}) at {_fmt(self.sim_time, 's')}: {self.detail}"
        return f"{self.state} at {_fmt(self.sim_time, 's')}"


#: Record classes by DiagnosticStatus name.
RECORD_TYPES = {
    cls.NAME: cls
    for cls in (RotorHealthRecord, DiagnosisRecord, FaultStatusRecord, ControllerStatusRecord, SimStatusRecord)
}
