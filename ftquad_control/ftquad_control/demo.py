"""``make demo``: the paper's scenario end to end, then the mid-flight fault and the baseline.

1. config/paper.yaml (M2 dead from t = 0, three-rotor law): metrics table, Figs. 1–3 and the extra
   plots under runs/paper/, metrics JSON in runs/paper/metrics.json.
2. config/midflight_fault.yaml (nominal flight, M2 fails at 10 s, switch after the detection delay):
   runs/midflight_fault/.
3. Baseline: the same mid-flight fault with the nominal law kept in charge (no fault tolerance):
   runs/baseline_nominal_only/.
"""

from __future__ import annotations

import argparse
import sys

from .headless_cli import main as headless_main
from .scenario import CONFIG_DIR

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ftquad demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (15 s each)")
    args = parser.parse_args(argv)
    short = ["--set", "sim.duration=15"] if args.quick else []
    runs = [
        ("paper", str(CONFIG_DIR / "paper.yaml"), []),
        ("midflight_fault", str(CONFIG_DIR / "midflight_fault.yaml"), []),
        (
            "baseline_nominal_only",
            str(CONFIG_DIR / "midflight_fault.yaml"),
            ["--set", "controller.law=nominal_only", "--set", "sim.duration=13", "--set",
             "scenario.name=baseline_nominal_only"],
        ),
    ]
    codes = {}
    for name, params, extra in runs:
        print(f"\n=== {name} ===", flush=True)
        out = f"runs/{name}"
        codes[name] = headless_main([params, "--out", out, "--json", f"{out}/metrics.json", *short, *extra])
    # The baseline is expected to fail: that is the point of the seed's law.
    failed = [n for n in ("paper", "midflight_fault") if codes[n] != 0]
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
        return 1
    print("\nbaseline (nominal law after the fault) exit code:", codes["baseline_nominal_only"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
