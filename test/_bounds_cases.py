"""Inputs built to be expensive, each run through an entry point in a forked process with a wall-time
and memory watchdog; prints one JSON object per case (used by test_params_bounds.py).

    python test/_bounds_cases.py [CASE ...]

Each case is a params file, ``--set`` items, or a node started with a params file. The parent
imports everything first (so a case's time is its own), forks one child per case and measures the
child's wall time and peak resident memory; a child still running after ``KILL_AFTER`` seconds or
above ``KILL_ABOVE_MB`` is killed (the code before issue 10 ran some of these until killed).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "config" / "paper.yaml"
KILL_AFTER = 20.0  # s of wall time
KILL_ABOVE_MB = 1500.0

from ftquad_control.tools import headless_cli, scenario_runner, sweep_cli  # noqa: E402


def _expression_path(sigma: list[str]) -> str:
    items = ", ".join(f'"{s}"' for s in sigma)
    expression = f"      type: expression\n      sigma: [{items}]\n      #"
    return PAPER.read_text().replace("      type: paper_curve ", expression)


def _identities(n: int) -> list[str]:
    """A unit circle plus n trigonometric identities equal to 0 that sympy does not cancel on its own:
    |σ′|² is identically 1 but its expression grows with n (old code: sympy.simplify of it)."""
    e = [f"(sin({2 * k}*lam)-2*sin({k}*lam)*cos({k}*lam))" for k in range(1, n + 1)]
    f = [f"(cos({2 * k}*lam)-cos({k}*lam)**2+sin({k}*lam)**2)" for k in range(1, n + 1)]
    a = "+".join(e[k] if k % 2 else f[k] for k in range(n))
    b = "+".join(f[k] if k % 2 else e[k] for k in range(n))
    return [f"cos(lam)+{a}", f"sin(lam)+{b}", "0"]


def _alias_bomb(width: int = 9, depth: int = 9) -> str:
    lines = ["/**:", "  ros__parameters:", "    m0: &m0 {" + ", ".join(f"k{i}: 1" for i in range(width)) + "}"]
    for d in range(1, depth):
        lines.append(f"    m{d}: &m{d} {{" + ", ".join(f"k{i}: *m{d - 1}" for i in range(width)) + "}")
    return "\n".join(lines) + "\n"


def _deep(levels: int) -> str:
    return "/**:\n  ros__parameters:\n    v: " + "{a: " * levels + "1" + "}" * levels + "\n"


def _many_parameters(n: int) -> str:
    return "/**:\n  ros__parameters:\n" + "".join(f"    k{i}: {i}\n" for i in range(n))


#: name → (entry point, payload): "file" (params file text, through ftquad_headless), "load" (the
#: same, only Scenario.from_file: an input that must be accepted), "runner" (through ftquad_run),
#: "sweep", "set" (--set items on paper.yaml), "node" (a path_follower node in-process with that
#: params file).
CASES: dict[str, tuple[str, object]] = {
    "alias_bomb": ("file", _alias_bomb()),
    "alias_bomb_ftquad_run": ("runner", _alias_bomb()),
    "deep_nesting": ("file", _deep(900)),
    "large_file": ("file", _many_parameters(400_000)),
    "many_parameters": ("file", _many_parameters(40_000)),
    "largest_file": ("file", "/**:\n  ros__parameters:\n" + "".join(
        f"    k{i}: [" + ", ".join(["0.123456"] * 9_999) + "]\n" for i in range(10))),
    "many_sections": ("file", "".join(f"n{i}:\n  ros__parameters:\n    a: 1\n" for i in range(2000))),
    "long_scalar": ("file", PAPER.read_text().replace("      name: paper", "      name: " + "x" * 500_000)),
    "huge_number": ("file", PAPER.read_text().replace("mass: 4.493", "mass: 1" + "0" * 60_000)),
    "power_tower": ("file", _expression_path(["9**9**9*lam", "0", "0"])),
    "long_expression": ("file", _expression_path(["+".join(["lam"] * 3000), "0", "0"])),
    "nested_functions": ("file", _expression_path(["sin(" * 100 + "lam" + ")" * 100, "0", "0"])),
    "derivative_explosion": ("file", _expression_path(["*".join(f"sin(lam+{k})" for k in range(1, 25)), "0", "lam"])),
    "nested_exp": ("file", _expression_path(["exp(" * 30 + "0.01*lam" + ")" * 30, "0", "lam"])),
    "huge_constant": ("file", _expression_path(["exp(exp(exp(10)))*lam", "0", "0"])),
    "simplify_explosion": ("file", _expression_path(_identities(22))),
    "simplify_large_accepted": ("load", _expression_path(_identities(11))),
    "speed_expression_explosion": ("file", PAPER.read_text().replace(
        "      profile: constant", "      profile: expression\n      expression: \"0.3+"
        + "*".join(f"sin(arc+{k})" for k in range(1, 30)) + "\"")),
    "sweep_alias_bomb": ("sweep", _alias_bomb()),
    "set_long_list": ("set", ["path.type=expression", 'path.sigma=["' + "+".join(["lam"] * 12000) + '", "0", "0"]']),
    "set_too_long": ("set", ["scenario.name=" + "x" * 70_000]),
    "set_huge_number": ("set", ["sim.duration=" + "9" * 5000]),
    "set_power_tower": ("set", ["speed.profile=expression", "speed.expression=2**2**2**2**2**2"]),
    "node_power_tower": ("node", _expression_path(["9**9**9*lam", "0", "0"])),
}


def _cli(main: Callable[[list[str]], int], argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue()


def _node(params: str) -> tuple[int, str]:
    import rclpy
    from ftquad_control.nodes.path_follower_node import PathFollowerNode
    from ftquad_msgs_py.param_schema import RosParameterError

    rclpy.init(args=[])
    try:
        node = PathFollowerNode(cli_args=["--ros-args", "--params-file", params])
        node.destroy_node()
        return 0, ""
    except RosParameterError as exc:
        return 2, f"path_follower: invalid parameters: {exc}\n"
    finally:
        rclpy.try_shutdown()


def run(kind: str, payload, tmp: str) -> tuple[int, str]:
    """Run one case in this process; (exit status, stderr)."""
    quick = ["--set", "sim.duration=0.01"]
    if kind == "set":
        items = [arg for item in payload for arg in ("--set", item)]
        return _cli(headless_cli.main, [str(PAPER), "--no-figures", *quick, *items])
    path = Path(tmp) / "case.yaml"
    path.write_text(payload)
    if kind == "file":
        return _cli(headless_cli.main, [str(path), "--no-figures", *quick])
    if kind == "load":  # accepted: the scenario is built (the flight itself is not the point)
        from ftquad_control.scenario import Scenario

        Scenario.from_file(path)
        return 0, ""
    if kind == "runner":
        return _cli(scenario_runner.main, [str(path), "--in-process", "--quiet", *quick])
    if kind == "sweep":
        return _cli(sweep_cli.main, [str(path), "--vehicles", "1", *quick])
    if kind == "node":
        return _node(str(path))
    raise ValueError(kind)


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return 0.0


def measure(name: str, tmp: str) -> dict:
    kind, payload = CASES[name]
    read, write = os.pipe()
    start = time.monotonic()
    pid = os.fork()
    if pid == 0:  # the case
        os.close(read)
        try:
            code, err = run(kind, payload, tmp)
        except BaseException as exc:  # noqa: BLE001 - a traceback is what the test must not see
            code, err = 99, "".join(traceback.format_exception(exc))
        os.write(write, json.dumps({"code": code, "stderr": err[:4000]}).encode())
        os._exit(0)
    os.close(write)
    peak, outcome = 0.0, None
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            break
        peak = max(peak, _rss_mb(pid))
        elapsed = time.monotonic() - start
        if elapsed > KILL_AFTER or peak > KILL_ABOVE_MB:
            outcome = f"killed after {elapsed:.1f} s at {peak:.0f} MB"
            os.kill(pid, signal.SIGKILL)
            _, status, usage = os.wait4(pid, 0)
            break
        time.sleep(0.01)
    seconds = time.monotonic() - start
    with os.fdopen(read, "rb") as f:
        data = f.read()
    result = json.loads(data) if data else {"code": None, "stderr": outcome or "no result"}
    return {"case": name, "seconds": seconds, "peak_mb": max(peak, usage.ru_maxrss / 1024), **result}


def main(names: list[str]) -> int:
    baseline = _rss_mb(os.getpid())
    with tempfile.TemporaryDirectory() as tmp:
        for name in names or list(CASES):
            print(json.dumps({**measure(name, tmp), "baseline_mb": baseline}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
