"""A sweep's campaign report (``ftquad_sweep ... --report DIR``): the figures a researcher puts in a paper.

From the rows of a sweep (:func:`ftquad_control.tools.sweep.run_sweep`), PNG files (matplotlib, Agg) and
the numbers behind them (``campaign.json``):

* ``recovery_by_rotor.png``: recovered fraction per failed rotor (0: no fault), with the count;
* ``recovery_by_fault_time.png``: recovered fraction per fault-time bin;
* ``excursion.png``: the distribution of the largest transversal error after the fault (log scale),
  by outcome;
* ``outcome_<x>__<y>.png``: the outcome of every vehicle over two drawn variables (each pair of the
  first three varied keys; a vector key is shown as the size of its offset from the median draw).

A vehicle is *recovered* when its run completed and ended within ``recovered_within_m`` (default
5 mm, as bench_feasible.py) of the path; the other outcomes are its exit status (diverged,
tumbling, non_finite) or "completed" (completed farther from the path).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .output_paths import OutputError, make_folder, write_text  # noqa: E402

__all__ = ["outcome", "recovery_rates", "campaign_data", "write_campaign_report", "OUTCOMES"]

#: Outcomes in the order they are drawn, with their colours.
OUTCOMES = {"recovered": "tab:green", "completed": "tab:orange", "diverged": "tab:red", "tumbling": "tab:purple",
            "non_finite": "black"}


def outcome(row: dict[str, Any], recovered_within_m: float = 0.005) -> str:
    """The outcome of one vehicle: "recovered", "completed" (farther than ``recovered_within_m``, m) or its
    exit status."""
    status = row["exit_status"]
    if status == "completed":
        final = row.get("transversal_error_final_m")
        return "recovered" if final is not None and final <= recovered_within_m else "completed"
    return status


def recovery_rates(rows: Sequence[dict[str, Any]], groups: Sequence[Any], recovered_within_m: float = 0.005
                   ) -> dict[str, dict[str, float]]:
    """{group: {"vehicles": n, "recovered": k, "rate": k / n}} for each distinct value of ``groups`` (one per row)."""
    out: dict[str, dict[str, float]] = {}
    for group in sorted(set(groups)):
        members = [r for r, g in zip(rows, groups, strict=True) if g == group]
        recovered = sum(outcome(r, recovered_within_m) == "recovered" for r in members)
        out[str(group)] = {"vehicles": len(members), "recovered": recovered, "rate": recovered / len(members)}
    return out


def _drawn_scalar(rows: Sequence[dict[str, Any]], key: str) -> tuple[np.ndarray, str]:
    """A drawn key as one number per vehicle and its axis label: a vector as the norm of its offset from the
    median draw."""
    values = np.array([r["drawn"][key] for r in rows], dtype=float)
    if values.ndim == 1:
        return values, key
    return np.linalg.norm(values - np.median(values, axis=0), axis=1), f"|{key} − median draw|"


def _fault_time_bins(times: np.ndarray, count: int = 8) -> np.ndarray:
    finite = times[np.isfinite(times)]
    if finite.size == 0 or finite.min() == finite.max():
        return np.array([finite.min() - 0.5, finite.min() + 0.5]) if finite.size else np.array([0.0, 1.0])
    return np.linspace(finite.min(), finite.max(), min(count, max(2, finite.size // 4)) + 1)


def campaign_data(report: dict[str, Any], recovered_within_m: float = 0.005) -> dict[str, Any]:
    """The numbers of the figures: outcome counts, recovery by failed rotor and by fault-time bin, excursions."""
    rows = report["per_vehicle"]
    outcomes = [outcome(r, recovered_within_m) for r in rows]
    times = np.array([np.nan if r["fault_time_s"] is None else r["fault_time_s"] for r in rows], dtype=float)
    edges = _fault_time_bins(times)
    faulty = [i for i, r in enumerate(rows) if r["fault_rotor"] and np.isfinite(times[i])]
    bin_of = {i: int(np.clip(np.searchsorted(edges, times[i], side="right") - 1, 0, len(edges) - 2)) for i in faulty}
    by_time = recovery_rates([rows[i] for i in faulty], [bin_of[i] for i in faulty], recovered_within_m)
    return {
        "vehicles": len(rows),
        "recovered_within_m": recovered_within_m,
        "outcomes": {name: outcomes.count(name) for name in OUTCOMES if name in outcomes},
        "recovery_by_rotor": recovery_rates(rows, [r["fault_rotor"] for r in rows], recovered_within_m),
        "fault_time_bin_edges_s": edges.tolist(),
        "recovery_by_fault_time_bin": by_time,
        "largest_excursion_m": [r["transversal_error_max_after_fault_m"] for r in rows],
    }


def _save(fig, path: Path) -> Path:
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise OutputError(f"cannot write the report figure {path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return path


def write_campaign_report(report: dict[str, Any], folder: str | Path, recovered_within_m: float = 0.005
                          ) -> list[Path]:
    """Write the figures and ``campaign.json`` into ``folder`` (created if needed); returns the paths.

    :raises OutputError: the folder or a file cannot be written
    """
    out = make_folder(folder, "report folder")
    rows = report["per_vehicle"]
    data = campaign_data(report, recovered_within_m)
    title = f"{Path(report['params']).stem}, {len(rows)} vehicles (recovered: completed ≤ {recovered_within_m:g} m)"
    paths = []

    by_rotor = data["recovery_by_rotor"]
    fig, ax = plt.subplots(figsize=(6, 4))
    labels = [f"M{g}" if g != "0" else "no fault" for g in by_rotor]
    rates = [100 * v["rate"] for v in by_rotor.values()]
    bars = ax.bar(labels, rates, color="tab:green")
    for bar, v in zip(bars, by_rotor.values(), strict=True):
        ax.annotate(f"{v['recovered']}/{v['vehicles']}", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                    ha="center", va="bottom", fontsize=8)
    ax.set(ylim=(0, 105), ylabel="recovered (%)", xlabel="failed rotor", title=title)
    ax.title.set_fontsize(9)
    paths.append(_save(fig, out / "recovery_by_rotor.png"))

    edges = np.array(data["fault_time_bin_edges_s"])
    by_time = data["recovery_by_fault_time_bin"]
    fig, ax = plt.subplots(figsize=(6, 4))
    if by_time:
        centres = [(edges[int(b)] + edges[int(b) + 1]) / 2 for b in by_time]
        ax.bar(centres, [100 * v["rate"] for v in by_time.values()], width=0.9 * (edges[1] - edges[0]),
               color="tab:green")
        for c, v in zip(centres, by_time.values(), strict=True):
            ax.annotate(f"{v['recovered']}/{v['vehicles']}", (c, 100 * v["rate"]), ha="center", va="bottom", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no vehicle with a fault", ha="center", transform=ax.transAxes)
    ax.set(ylim=(0, 105), ylabel="recovered (%)", xlabel="fault time (s)", title=title)
    ax.title.set_fontsize(9)
    paths.append(_save(fig, out / "recovery_by_fault_time.png"))

    fig, ax = plt.subplots(figsize=(6, 4))
    excursions = [(outcome(r, recovered_within_m), r["transversal_error_max_after_fault_m"]) for r in rows]
    values = np.array([e for _, e in excursions if e is not None and e > 0], dtype=float)
    if values.size:
        bins = np.logspace(np.log10(values.min()), np.log10(values.max()) + 1e-9, 30)
        stacks = [(name, [e for o, e in excursions if o == name and e is not None and e > 0]) for name in OUTCOMES]
        stacks = [(n, v) for n, v in stacks if v]
        ax.hist([v for _, v in stacks], bins=bins, stacked=True, color=[OUTCOMES[n] for n, _ in stacks],
                label=[n for n, _ in stacks])
        ax.set_xscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no excursion after a fault", ha="center", transform=ax.transAxes)
    ax.set(xlabel="largest transversal error after the fault (m)", ylabel="vehicles", title=title)
    ax.title.set_fontsize(9)
    paths.append(_save(fig, out / "excursion.png"))

    keys = list(report["vary"])[:3]
    for a in range(len(keys)):
        for b in range(a + 1, len(keys)):
            x, xlabel = _drawn_scalar(rows, keys[a])
            y, ylabel = _drawn_scalar(rows, keys[b])
            kinds = np.array([outcome(r, recovered_within_m) for r in rows])
            fig, ax = plt.subplots(figsize=(6, 4.5))
            for name, colour in OUTCOMES.items():
                mask = kinds == name
                if np.any(mask):
                    ax.scatter(x[mask], y[mask], s=12, color=colour, label=f"{name} ({int(mask.sum())})")
            ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
            ax.title.set_fontsize(9)
            ax.legend(fontsize=8)
            paths.append(_save(fig, out / f"outcome_{keys[a]}__{keys[b]}.png"))

    paths.append(write_text(out / "campaign.json", json.dumps(data, indent=1) + "\n", "report data file"))
    return paths
