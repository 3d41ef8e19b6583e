"""Monte Carlo campaigns: per-vehicle draws, chunks of vehicles flown by ``headless.simulate`` with
streamed metrics, locally or as tasks on a Dask cluster, and the campaign's summary.

A vehicle's row (its drawn values and metrics) depends only on the params, the seed and its index:

* each ``--vary`` key draws from its own generator, seeded by (seed, the key), vehicle after vehicle,
  so vehicle i's values are the same in a sweep of 10 or 10⁶ vehicles, whatever the option order;
* its metrics are streamed as it flies (:mod:`ftquad_control.tools.metrics` accumulators: running maxima,
  last-third windows, event times), per vehicle, so they equal its single headless run with the same
  values bit for bit on the compiled engine, whatever the chunk it flies in, the other vehicles of
  that chunk, the number of chunks or workers (the numpy engine's batched linear algebra rounds
  differently for different batch sizes: equal to ~1e-12 there). With sensor noise (``noise.*``)
  each vehicle draws its noise from its own stream, whose seed is drawn like a ``--vary`` key and
  reported as its ``noise.seed``: its single run is the one with ``--set noise.seed=`` that value.

:func:`run_sweep` cuts the vehicles into chunks (:func:`chunk_bounds`), flies each with
:func:`fly_chunk` (in this process, or as a Dask task: ``dask="tcp://HOST:8786"`` or ``"local:N"``)
and gathers the rows as chunks finish. A chunk whose worker dies is rerun by Dask; its rows are the
same.
"""

from __future__ import annotations

import difflib
import functools
import json
import math
import time
import zlib
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftquad_control.headless import announce_mode, scenario_engine, simulate
from ftquad_control.scenario import PLANT_KEYS, Scenario, ScenarioError, per_vehicle_plant_models

from .metrics import METRIC_KEYS
from .run_report import result_metrics

__all__ = ["Variation", "parse_variation", "SweepError", "Draws", "draw", "ChunkTask", "ChunkResult", "fly_chunk",
           "chunk_bounds", "run_sweep", "summarize", "diagnosis_summary", "VARIABLE_KEYS", "parse_dask_address",
           "csv_text"]

#: Per-vehicle keys: state slices of the initial 12-state, or fault arguments of simulate().
STATE_SLICES = {
    "initial.attitude": slice(0, 3),
    "initial.body_rates": slice(3, 6),
    "initial.position": slice(6, 9),
    "initial.velocity": slice(9, 12),
}
FAULT_KEYS = {"fault.rotor": "fault_rotor", "fault.time": "fault_time", "fault.health": "fault_health",
              "fault.detection_delay": "detection_delay"}
#: plant.vehicle.* / plant.rotors.*: the simulated vehicle's model apart from the controller's (model mismatch).
VARIABLE_KEYS = tuple(STATE_SLICES) + tuple(FAULT_KEYS) + PLANT_KEYS
#: The plant keys bound together (the triangle inequality of a rigid body's principal moments).
INERTIA_KEYS = ("plant.vehicle.inertia_x", "plant.vehicle.inertia_y", "plant.vehicle.inertia_z")
#: Default vehicles per chunk (one simulate call; the compiled engine runs a chunk's vehicles on every core).
DEFAULT_CHUNK = 256


class SweepError(ValueError):
    """A sweep option that cannot be applied; the message names the option and the accepted values."""


@dataclass(frozen=True)
class Variation:
    """One ``--vary`` item: kind "offset" (±D, or ±P% of the file's value when ``relative``), "uniform"
    (A:B) or "choice" (a,b,c)."""

    key: str
    kind: str
    values: tuple[float, ...]
    text: str
    relative: bool = False

    def sample(self, base, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` draws around ``base`` (a scalar or a vector), shape (n,) + base's shape."""
        base = np.asarray(base, dtype=float)
        shape = (n,) + base.shape
        if self.kind == "offset" and self.relative:
            return base * (1.0 + rng.uniform(-self.values[0] / 100.0, self.values[0] / 100.0, shape))
        if self.kind == "offset":
            return base + rng.uniform(-self.values[0], self.values[0], shape)
        if self.kind == "uniform":
            lo, hi = self.values
            if self.key == "fault.rotor":
                return rng.integers(int(lo), int(hi) + 1, shape).astype(float)
            return rng.uniform(lo, hi, shape)
        return rng.choice(np.asarray(self.values), shape)


def parse_variation(item: str) -> Variation:
    """``"fault.time=5:15"`` → Variation; SweepError names the item and the accepted forms and keys."""
    key, sep, spec = item.partition("=")
    key, spec = key.strip(), spec.strip().replace(" ", "")
    if not sep or not spec:
        raise SweepError(f"--vary {item!r}: expected KEY=SPEC, e.g. initial.position=±0.5, fault.time=5:15 or "
                         "plant.vehicle.mass=±10%")
    if key not in VARIABLE_KEYS:
        from ftquad_msgs_py.param_schema import PARAM_BY_KEY

        if key in PARAM_BY_KEY:
            raise SweepError(f"--vary {key}: not variable per vehicle; accepted: {', '.join(VARIABLE_KEYS)} "
                             f"(use --set {key}=VALUE for one value per run)")
        close = [k for k in VARIABLE_KEYS if k.endswith("." + key)] or \
            (difflib.get_close_matches(key, VARIABLE_KEYS, n=1, cutoff=0.6) if len(key) <= 200 else [])
        hint = f"did you mean {close[0]}?" if close else f"accepted: {', '.join(VARIABLE_KEYS)}"
        raise SweepError(f"--vary {key[:100]}: unknown key ({hint})")
    offset = spec[0] == "±" or spec.startswith("+-")
    if offset and key == "fault.rotor":
        raise SweepError("--vary fault.rotor: use A:B or a list such as 1,2,3,4 for rotors")
    try:
        if offset:
            width_text = spec.lstrip("±").removeprefix("+-")
            relative = width_text.endswith("%")
            width = float(width_text.removesuffix("%"))
            if not (math.isfinite(width) and width >= 0):
                raise ValueError
            return Variation(key, "offset", (width,), spec, relative)
        if ":" in spec:
            lo, hi = (float(v) for v in spec.split(":"))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError
            return Variation(key, "uniform", (lo, hi), spec)
        values = tuple(float(v) for v in spec.split(","))
        if not all(math.isfinite(v) for v in values):
            raise ValueError
        return Variation(key, "choice", values, spec)
    except ValueError:
        raise SweepError(f"--vary {item!r}: SPEC must be ±D, ±P%, A:B (A ≤ B) or a,b,c with finite numbers") from None


def _check(variation: Variation, samples: np.ndarray) -> None:
    key = variation.key
    if key == "fault.rotor" and not np.all(np.isin(samples, (0, 1, 2, 3, 4))):
        raise SweepError(f"--vary fault.rotor={variation.text}: rotors are 0 (no fault) or 1..4")
    if key == "fault.health" and not np.all((samples >= 0) & (samples <= 1)):
        raise SweepError(f"--vary fault.health={variation.text}: health must stay in [0, 1]")
    if key in ("fault.time", "fault.detection_delay") and not np.all(samples >= 0):
        raise SweepError(f"--vary {key}={variation.text}: must stay ≥ 0 s")


def plant_base(scenario: Scenario, key: str) -> float:
    """The scenario's plant value of a ``plant.vehicle.*`` / ``plant.rotors.*`` key (kg, kg·m², m, N, s...)."""
    section, name = key.split(".")[1:]
    return float(getattr(scenario.plant_vehicle if section == "vehicle" else scenario.plant_rotors, name))


def _range_ends(variation: Variation, base: float) -> np.ndarray:
    """The lowest and highest value ``variation`` can draw around the scalar ``base``, (2,)."""
    if variation.kind == "offset":
        width = abs(base) * variation.values[0] / 100.0 if variation.relative else variation.values[0]
        return np.array([base - width, base + width])
    return np.array([min(variation.values), max(variation.values)])


def _generator(seed: int, key: str) -> np.random.Generator:
    """The draws of one key: its own stream, so vehicle i's value depends on the seed, the key and i only."""
    return np.random.default_rng([int(seed), zlib.crc32(key.encode())])


@dataclass
class Draws:
    """Every vehicle's drawn values.

    Attributes:
        initial_states: (n, 12) initial plant states.
        fault: simulate() fault arguments (fault_rotor, fault_time, ...) → (n,).
        plant: plant model keys → (n,) (simulate's plant_values).
        drawn: each --vary key → its values, (n,) or (n, 3); with sensor noise also ``noise.seed``.
        noise_seeds: (n,) each vehicle's own sensor-noise seed (None without noise).
    """

    initial_states: np.ndarray
    fault: dict[str, np.ndarray] = field(default_factory=dict)
    plant: dict[str, np.ndarray] = field(default_factory=dict)
    drawn: dict[str, np.ndarray] = field(default_factory=dict)
    noise_seeds: np.ndarray | None = None

    def part(self, start: int, stop: int) -> Draws:
        """Vehicles start ≤ i < stop."""
        sl = slice(start, stop)
        return Draws(self.initial_states[sl].copy(), {k: v[sl].copy() for k, v in self.fault.items()},
                     {k: v[sl].copy() for k, v in self.plant.items()}, {k: v[sl].copy() for k, v in self.drawn.items()},
                     None if self.noise_seeds is None else self.noise_seeds[sl].copy())


def draw(scenario: Scenario, variations: Sequence[Variation], n: int, seed: int) -> Draws:
    """The draws of ``n`` vehicles; SweepError names the option for a range that makes a parameter invalid."""
    keys = [v.key for v in variations]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise SweepError(f"--vary {repeated[0]}: given more than once; give each key one SPEC")
    out = Draws(np.tile(scenario.initial_state, (n, 1)))
    base_fault = {"fault.rotor": scenario.fault.rotor, "fault.time": scenario.fault.time,
                  "fault.health": scenario.fault.health, "fault.detection_delay": scenario.fault.detection_delay}
    for v in variations:
        rng = _generator(seed, v.key)
        if v.key in STATE_SLICES:
            sl = STATE_SLICES[v.key]
            out.initial_states[:, sl] = v.sample(scenario.initial_state[sl], n, rng)
            out.drawn[v.key] = out.initial_states[:, sl].copy()
        elif v.key in PLANT_KEYS:
            ends = _range_ends(v, plant_base(scenario, v.key))  # the range on its own, whatever is drawn
            coupled = v.key in INERTIA_KEYS and sum(k in INERTIA_KEYS for k in keys) > 1
            try:
                if not coupled:  # inertias varied together: their triangle inequality is checked per draw below
                    per_vehicle_plant_models(scenario, {v.key: ends}, 2)
            except ScenarioError as exc:
                reason = str(exc).split(" (vehicle ")[0]
                raise SweepError(f"--vary {v.key}={v.text}: its range [{ends[0]:.6g}, {ends[1]:.6g}] makes the "
                                 f"plant invalid: {reason}") from None
            out.plant[v.key] = out.drawn[v.key] = v.sample(plant_base(scenario, v.key), n, rng)
        else:
            samples = v.sample(base_fault[v.key], n, rng)
            _check(v, samples)
            out.fault[FAULT_KEYS[v.key]] = samples.astype(np.int64) if v.key == "fault.rotor" else samples
            out.drawn[v.key] = out.fault[FAULT_KEYS[v.key]]
    if scenario.noise.enabled:  # each vehicle its own noise stream, drawn like a --vary key
        out.noise_seeds = _generator(seed, "noise.seed").integers(0, 2**31, n, dtype=np.int64)
        out.drawn["noise.seed"] = out.noise_seeds
    if out.plant:  # the combination (e.g. the inertia triangle inequality), vehicle by vehicle
        try:
            per_vehicle_plant_models(scenario, out.plant, n)
        except ScenarioError as exc:
            texts = [f"{v.key}={v.text}" for v in variations if v.key in out.plant]
            raise SweepError(f"--vary {', '.join(texts)}: draws an invalid plant: {exc}") from None
    return out


@dataclass(frozen=True)
class ChunkTask:
    """One chunk of a sweep, everything a worker needs (plain data: it travels to Dask workers).

    Attributes:
        params: the scenario's flat parameters (the file with --set applied); name: its name.
        start: index of the chunk's first vehicle; draws: the chunk's draws.
        duration: simulated time per vehicle, s; engine: "compiled" or "numpy".
        history_folder: write the chunk's histories there (``chunk_<start>.npz``), None: no histories.
        threads: the compiled engine's threads (None: one per core).
    """

    params: dict[str, Any]
    name: str
    start: int
    draws: Draws
    duration: float
    engine: str
    history_folder: str | None = None
    threads: int | None = None


@dataclass
class ChunkResult:
    """What a chunk gives back: one row per vehicle (index, drawn values, metrics), simulated vehicle-s,
    and the wall time of its simulate call, s."""

    start: int
    rows: list[dict[str, Any]]
    simulated_s: float
    wall_s: float


@functools.lru_cache(maxsize=8)
def _scenario(params_json: str, name: str) -> Scenario:
    return Scenario.from_params(json.loads(params_json), name=name)


def fly_chunk(task: ChunkTask) -> ChunkResult:
    """Fly one chunk (a worker's task): one simulate call without histories (unless asked), its metrics."""
    scenario = _scenario(json.dumps(task.params, sort_keys=True), task.name)
    d = task.draws
    size = d.initial_states.shape[0]
    begin = time.perf_counter()
    result = simulate(scenario, size=size, initial_states=d.initial_states, duration=task.duration,
                      engine=task.engine, plant_values=d.plant or None, keep_history=task.history_folder is not None,
                      threads=task.threads, noise_seeds=d.noise_seeds, **d.fault)
    wall = time.perf_counter() - begin
    rows = []
    for i in range(size):
        row: dict[str, Any] = {"vehicle": task.start + i,
                               "drawn": {key: np.asarray(values[i]).tolist() for key, values in d.drawn.items()}}
        row.update(result_metrics(result, i))
        rows.append(row)
    if task.history_folder is not None:
        _save_history(Path(task.history_folder) / f"chunk_{task.start:09d}.npz", result, task.start)
    simulated = float(sum(r["duration_s"] for r in rows))
    return ChunkResult(task.start, rows, simulated, wall)


def _save_history(path: Path, result, start: int) -> None:
    arrays = {name: getattr(result, name) for name in ("time", "state", "rotor_command", "rotor_thrust", "wrench",
                                                       "mode", "status", "distance", "speed", "arc_length",
                                                       "yaw_rate", "saturated", "end_step")}
    arrays["first_vehicle"] = np.array(start)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def chunk_bounds(vehicles: int, chunk: int) -> list[tuple[int, int]]:
    """[(start, stop), ...] covering 0..vehicles in chunks of ``chunk`` vehicles (the last one shorter)."""
    return [(start, min(start + chunk, vehicles)) for start in range(0, vehicles, chunk)]


# --- executors ---------------------------------------------------------------------------------------


def parse_dask_address(text: str) -> tuple[str, int | str]:
    """``"local:N"`` → ("local", N); ``"tcp://HOST:PORT"`` → ("tcp", the address). SweepError otherwise."""
    if text.startswith("local:"):
        count = text.removeprefix("local:")
        if not count.isdigit() or int(count) < 1:
            raise SweepError(f"--dask {text}: local:N needs N ≥ 1 workers (e.g. local:2)")
        return "local", int(count)
    if text.startswith("tcp://"):
        host, sep, port = text.removeprefix("tcp://").rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise SweepError(f"--dask {text}: expected tcp://HOST:PORT (PORT 1..65535), e.g. tcp://10.0.0.5:8786")
        return "tcp", text
    raise SweepError(f"--dask {text}: expected tcp://HOST:PORT (an existing scheduler) or local:N (N local workers)")


class _DaskSession:
    """A Dask client on an existing scheduler or on a LocalCluster of single-threaded workers on 127.0.0.1."""

    def __init__(self, address: str, connect_timeout: float = 10.0):
        kind, value = parse_dask_address(address)
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SweepError(f"--dask {address}: the Dask distributed package is not installed "
                             "(pip install -r requirements.txt)") from None
        self.cluster = None
        try:
            if kind == "local":
                self.cluster = LocalCluster(n_workers=int(value), threads_per_worker=1, processes=True,
                                            host="127.0.0.1", dashboard_address=None, silence_logs=40)
                self.client = Client(self.cluster, timeout=connect_timeout)
            else:
                self.client = Client(str(value), timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise SweepError(f"--dask {address}: cannot reach the Dask scheduler ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'no answer'})") from None
        self.address = address

    @property
    def workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def run(self, tasks: Sequence[ChunkTask]) -> Iterator[ChunkResult]:
        from distributed import as_completed

        futures = [self.client.submit(fly_chunk, task, pure=False) for task in tasks]
        # Bound to this session's client: as_completed defaults to the process's default client's
        # loop, another Client's when the caller has its own (dask/distributed#4317).
        for future in as_completed(futures, loop=self.client.loop):
            yield future.result()
            future.release()

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
        if self.cluster is not None:
            self.cluster.close()


def _local_run(tasks: Sequence[ChunkTask]) -> Iterator[ChunkResult]:
    for task in tasks:
        yield fly_chunk(task)


# --- the campaign ------------------------------------------------------------------------------------


def _summary(values: list) -> dict[str, Any]:
    finite = np.array([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if finite.size == 0:
        return {"count": 0, "min": None, "median": None, "p95": None, "max": None}
    return {"count": int(finite.size), "min": float(finite.min()), "median": float(np.median(finite)),
            "p95": float(np.percentile(finite, 95)), "max": float(finite.max())}


def summarize(per_vehicle: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """min / median / p95 / max (and count of defined values) of every numeric metric over vehicles."""
    out: dict[str, dict[str, Any]] = {}
    for key in METRIC_KEYS:
        values = [m.get(key) for m in per_vehicle]
        if key in ("exit_status", "fault_rotor", "detected_rotor", "false_alarm"):  # labels, counted elsewhere
            continue
        if values and isinstance(values[0], list):
            for r in range(len(values[0])):
                out[f"{key}[m{r + 1}]"] = _summary([v[r] for v in values])
        else:
            out[key] = _summary(values)
    return out


def diagnosis_summary(per_vehicle: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """What the residual diagnoser did over the vehicles.

    Returns: faults (vehicles with a fault injected), detected (the injected rotor detected, no
    false alarm), undetected (faults not detected: losses below ``diagnoser.min_loss``, or runs
    that ended first), false_alarms (vehicles whose detection named another rotor or came before
    the injection, faulty or not), latency_s (min / median / p95 / max of the detection latency, s).
    """
    faults = [m for m in per_vehicle if m.get("fault_rotor")]
    detected = [m for m in faults if m.get("detected_rotor") == m.get("fault_rotor") and not m.get("false_alarm")]
    return {
        "faults": len(faults),
        "detected": len(detected),
        "undetected": sum(1 for m in faults if not m.get("detected_rotor")),
        "false_alarms": sum(1 for m in per_vehicle if m.get("false_alarm")),
        "latency_s": _summary([m.get("diagnoser_latency_s") for m in per_vehicle]),
    }


def run_sweep(params_file: str, vehicles: int, variations: Sequence[Variation], seed: int = 0,
              overrides: dict | None = None, duration: float | None = None, chunk: int | None = None,
              engine: str | None = None, dask: str | None = None, history_folder: str | None = None,
              on_chunk: Callable[[ChunkResult, int], None] | None = None, batch: int | None = None,
              threads: int | None = None, connect_timeout: float = 10.0) -> dict[str, Any]:
    """Run the sweep; returns the report (the --json content, rows in vehicle order under ``per_vehicle``).

    Args:
        params_file, overrides: the scenario (``--set`` overrides applied to every vehicle).
        vehicles: how many; variations: the ``--vary`` items; seed: of the draws.
        duration: simulated time per vehicle, s (default the file's).
        chunk: vehicles per simulate call / Dask task (default 256 locally; with Dask, enough chunks
            to keep every worker busy); ``batch`` is its former name.
        engine: "compiled" or "numpy" (default the scenario's).
        dask: None (this process), ``"tcp://HOST:PORT"`` (an existing scheduler) or ``"local:N"``.
        history_folder: keep every chunk's histories there (``chunk_<first vehicle>.npz``); None: none.
        on_chunk: called with (each finished chunk, vehicles done so far) as chunks finish.
        threads: the compiled engine's threads per chunk (default one per core; 1 on Dask workers).
        connect_timeout: how long to try to reach a Dask scheduler, s.

    Raises SweepError / ScenarioError for bad options, before any vehicle flies.
    """
    chunk = batch if chunk is None else chunk
    if vehicles < 1:
        raise SweepError(f"--vehicles: need at least 1, got {vehicles}")
    if chunk is not None and chunk < 1:
        raise SweepError(f"--chunk: need at least 1 vehicle per chunk, got {chunk}")
    scenario = Scenario.from_file(params_file, overrides)
    chosen = scenario_engine(scenario, engine)
    draws = draw(scenario, variations, vehicles, seed)
    run_duration = float(scenario.duration if duration is None else duration)
    if not (math.isfinite(run_duration) and run_duration > 0):
        raise SweepError(f"--duration: must be a finite time > 0 s, got {run_duration!r}")
    session = _DaskSession(dask, connect_timeout) if dask else None
    try:
        workers = session.workers if session else 1
        if chunk is None:
            chunk = DEFAULT_CHUNK if session is None else \
                max(1, min(DEFAULT_CHUNK, math.ceil(vehicles / (4 * workers))))
        bounds = chunk_bounds(vehicles, chunk)
        per_task_threads = threads if threads is not None else (1 if session else None)
        tasks = [ChunkTask(dict(scenario.params), scenario.name, start, draws.part(start, stop), run_duration, chosen,
                           history_folder, per_task_threads) for start, stop in bounds]
        rows: list[dict[str, Any]] = []
        wall_simulate = 0.0
        simulated = 0.0
        begin = time.perf_counter()
        for result in (session.run(tasks) if session else _local_run(tasks)):
            rows += result.rows
            wall_simulate += result.wall_s
            simulated += result.simulated_s
            if on_chunk is not None:
                on_chunk(result, len(rows))
        wall = time.perf_counter() - begin
    finally:
        if session is not None:
            session.close()
    rows.sort(key=lambda r: r["vehicle"])
    return {
        "params": str(params_file),
        "vehicles": vehicles,
        "seed": seed,
        "vary": {v.key: v.text for v in variations},
        "set": dict(overrides or {}),
        "engine": chosen,
        "announce": announce_mode(scenario),
        "duration_s": run_duration,
        "chunk": chunk,
        "chunks": len(bounds),
        "executor": dask or "local",
        "workers": workers,
        "wall_time_s": wall,
        "simulate_wall_time_s": wall_simulate,
        "simulated_vehicle_seconds": simulated,
        "vehicle_seconds_per_second": simulated / wall if wall > 0 else None,
        "exit_status": dict(Counter(m["exit_status"] for m in rows)),
        "distribution": summarize(rows),
        "diagnosis": diagnosis_summary(rows),
        "per_vehicle": rows,
    }


def _flat_columns(row: dict[str, Any]) -> dict[str, Any]:
    """One CSV row: vehicle, drawn values (vectors as key[0], key[1], key[2]), metrics (per rotor: key[m1]...)."""
    out: dict[str, Any] = {"vehicle": row["vehicle"]}
    for key, value in row["drawn"].items():
        if isinstance(value, list):
            out.update({f"{key}[{j}]": v for j, v in enumerate(value)})
        else:
            out[key] = value
    for key in METRIC_KEYS:
        value = row.get(key)
        if isinstance(value, list):
            out.update({f"{key}[m{j + 1}]": v for j, v in enumerate(value)})
        else:
            out[key] = value
    return out


def csv_text(per_vehicle: Sequence[dict[str, Any]]) -> str:
    """The rows as CSV (header first; empty cells for undefined metrics; floats with every digit)."""
    import csv
    import io

    flat = [_flat_columns(r) for r in per_vehicle]
    columns = list(flat[0]) if flat else ["vehicle"]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for r in flat:
        writer.writerow(["" if r.get(c) is None else repr(r[c]) if isinstance(r[c], float) else r[c]
                         for c in columns])
    return buffer.getvalue()

