"""Bounded cost for any input: params files, expressions and ``--set`` values built to be expensive are
accepted or refused within a few seconds and bounded memory, with a one-line message naming the
field and the limit, exit status 2 and no traceback.

Issue 10, finding 3: some small params files or expressions made the tools run until killed and grow
memory by gigabytes (YAML aliases expanded by the flattening, ``9**9**9`` computed exactly by sympy,
fifth derivatives of long products, sympy.simplify of large identities), and a long expression
ended in a RecursionError traceback. Each case runs in its own forked process (test/_bounds_cases.py)
with a watchdog that kills it after 20 s or above 1.5 GB.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _bounds_cases import CASES  # noqa: E402

#: A case's wall time (s, fork to exit; imports excluded) and peak resident memory (MB) limits.
MAX_SECONDS = 5.0
MAX_PEAK_MB = 600.0

#: case → (exit status, substrings of the one-line message: the field and the limit).
EXPECTED: dict[str, tuple[int, tuple[str, ...]]] = {
    "alias_bomb": (2, ("line 4", "alias *m0 is not supported")),
    "alias_bomb_ftquad_run": (2, ("line 4", "alias *m0 is not supported")),
    "sweep_alias_bomb": (2, ("line 4", "alias *m0 is not supported")),
    "deep_nesting": (2, ("line 3", "nesting deeper than 32 levels (limit)")),
    "large_file": (2, ("larger than the limit of 1048576 bytes",)),
    "many_parameters": (2, ("more than 10000 parameters (limit)",)),
    "largest_file": (2, ("line 3", "unknown parameter k0")),
    "many_sections": (2, ("more than 1000 node sections (limit)",)),
    "long_scalar": (2, ("line 10", "500000 characters exceeds the limit of 65536")),
    "huge_number": (2, ("line 13", "vehicle.mass: expected a double", "beyond the double range ±1.8e308")),
    "power_tower": (2, ("path.sigma[0]", "exceeds the limit of ±100")),
    "long_expression": (2, ("path.sigma[0]", "exceeds the limit of 1000")),
    "nested_functions": (2, ("path.sigma[0]", "over the limit of 40")),
    "derivative_explosion": (2, ("path.sigma[0]", "over the limit of 10000")),
    "nested_exp": (2, ("path.sigma[0]", "over the limit of 10000")),
    "huge_constant": (2, ("path.sigma[0]", "overflows (limit ±1.8e308)")),
    "simplify_explosion": (2, ("path.sigma[0]", "exceeds the limit of 400")),
    "simplify_large_accepted": (0, ()),
    "speed_expression_explosion": (2, ("speed.expression", "over the limit of 10000")),
    "set_long_list": (2, ("path.sigma[0]", "exceeds the limit of 1000")),
    "set_too_long": (2, ("--set scenario.name", "exceeds the limit of 65536")),
    "set_huge_number": (2, ("sim.duration: expected a double", "±1.8e308")),
    "set_power_tower": (2, ("speed.expression", "exceeds the limit of ±100")),
    "node_power_tower": (2, ("path_follower: invalid parameters: path.sigma[0]", "exceeds the limit of ±100")),
}


def test_every_case_has_an_expectation():
    assert set(EXPECTED) == set(CASES)


@pytest.fixture(scope="module")
def results() -> dict[str, dict]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    try:
        proc = subprocess.run([sys.executable, str(HERE / "_bounds_cases.py")], capture_output=True, text=True,
                              timeout=25.0 * len(CASES), env=env)
        out = proc.stdout
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
    found = {}
    for line in out.splitlines():
        if line.startswith("{"):
            item = json.loads(line)
            found[item["case"]] = item
    return found


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_expensive_input_is_handled_within_bounds(results, case):
    assert case in results, "the case did not finish (the runner was killed)"
    r = results[case]
    code, needles = EXPECTED[case]
    message = r["stderr"].strip()
    assert r["code"] == code, f"exit {r['code']} after {r['seconds']:.1f} s: {message[:300]}"
    assert "Traceback" not in message
    assert r["seconds"] < MAX_SECONDS, f"{r['seconds']:.1f} s"
    assert r["peak_mb"] < MAX_PEAK_MB, f"{r['peak_mb']:.0f} MB"
    if code:
        assert len(message.splitlines()) == 1, message
        for needle in needles:
            assert needle in message, message
