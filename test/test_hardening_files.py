"""Hardening of output locations: every tool given a folder or file it cannot create or write.

The tests run as root, so chmod cannot make a location unwritable. The unwritable locations are:
a path whose parent is a regular file (``afile/out``), a path under /proc (the kernel refuses new
entries there), an existing file where a folder is expected, and a folder where a file is.

Each command-line tool (bag recorder, ``ftquad_headless``, ``ftquad_analyze``, ``ftquad_sweep``)
runs as a subprocess (``sys.executable -m ...``; all of them at once, to keep the file fast) and
must exit with status 2 and one line on stderr naming the path and the reason, no traceback, and
fail before doing the work (nothing on stdout: no run, no sweep, no analysis). The library
functions behind them (``output_paths``, ``figures.write_figures``, ``run_report.result_figures``,
``BagWriter``, ``BagRecorder.close``) raise or report the same in-process.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import _ros_support as rs
import matplotlib.pyplot as plt
import numpy as np
import pytest
import rclpy
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.figures import FigureData, write_figures
from ftquad_control.tools.output_paths import OutputError, check_file, check_folder, make_folder, write_text
from ftquad_control.tools.run_report import result_figures
from ftquad_msgs_py.bag.recorder_node import BagRecorder, RecorderConfig
from ftquad_msgs_py.bag.writer import BagWriter, BagWriterError
from test_bag_analyze import write_run

PROC = Path("/proc/ftquad_out")
PARAMS = str(CONFIG_DIR / "paper.yaml")
QUICK = ["--set", "sim.duration=0.01", "--set", "sim.engine=numpy"]  # if a check failed to fire, a short run


@pytest.fixture(scope="module")
def places(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("outputs")
    (root / "afile").write_text("not a folder\n")
    (root / "adir").mkdir()
    write_run(root / "bag")
    return {"root": root, "afile": root / "afile", "adir": root / "adir", "bag": root / "bag"}


def _cases(p: dict[str, Path]) -> dict[str, tuple[list[str], Path, str]]:
    """id -> (arguments after ``python -m``, the path the error must name, a word of the reason)."""
    afile, adir, bag = p["afile"], p["adir"], p["bag"]
    recorder = ["ftquad_msgs_py.bag.recorder_node", "--ros-args", "-p"]
    run = ["ftquad_control.tools.scenario_runner", PARAMS, "--in-process", "--quiet", "--set", "sim.duration=0.01"]
    sweep = ["ftquad_control.tools.sweep_cli", PARAMS, "--vehicles", "2", "--duration", "0.01", "--engine", "numpy"]
    return {
        "recorder, parent is a file": ([*recorder, f"output:={afile}/bag"], afile / "bag", "is a file"),
        "recorder, under /proc": ([*recorder, f"output:={PROC}"], PROC, "No such file"),
        "recorder, output is a file": ([*recorder, f"output:={afile}"], afile, "exists"),
        "recorder, output is a file, overwrite": ([*recorder, f"output:={afile}", "-p", "overwrite:=true"], afile,
                                                  "not a directory"),
        "headless --out is a file": (["ftquad_control.tools.headless_cli", PARAMS, *QUICK, "--out", str(afile)], afile,
                                     "is a file"),
        "headless --json, parent is a file": (["ftquad_control.tools.headless_cli", PARAMS, *QUICK, "--no-figures",
                                               "--json", f"{afile}/m.json"], afile / "m.json", "is a file"),
        "headless --json under /proc": (["ftquad_control.tools.headless_cli", PARAMS, *QUICK, "--no-figures",
                                         "--json", f"{PROC}.json"], Path(f"{PROC}.json"), "No such file"),
        "analyze --out under /proc": (["ftquad_control.tools.analyze_cli", str(bag), "--out", str(PROC)], PROC,
                                      "No such file"),
        "analyze --out, parent is a file": (["ftquad_control.tools.analyze_cli", str(bag), "--out", f"{afile}/figs"],
                                            afile / "figs", "is a file"),
        "analyze --json is a folder": (["ftquad_control.tools.analyze_cli", str(bag), "--no-figures", "--json",
                                        str(adir)],
                                       adir, "is a folder"),
        "sweep --json, parent is a file": ([*sweep, "--json", f"{afile}/r.json"], afile / "r.json", "is a file"),
        "sweep --json under /proc": ([*sweep, "--json", f"{PROC}.json"], Path(f"{PROC}.json"), "No such file"),
        "ftquad_run --record, parent is a file": ([*run, "--record", f"{afile}/bag"], afile / "bag", "is a file"),
        "ftquad_run --record under /proc": ([*run, "--record", str(PROC)], PROC, "No such file"),
        "ftquad_run --json, parent is a file": ([*run, "--json", f"{afile}/m.json"], afile / "m.json", "is a file"),
    }


CASES = list(_cases({k: Path(k) for k in ("afile", "adir", "bag")}))


@pytest.fixture(scope="module")
def cli_runs(places):
    """Every case's (returncode, stdout, stderr), the processes run side by side."""
    cases = _cases(places)
    # In the outputs' folder, so that a default output created by mistake shows; ROS logs elsewhere.
    env = dict(os.environ, ROS_LOG_DIR=str(Path(os.environ["ROS_LOG_DIR"]).resolve()))
    procs = {name: subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, env=env, cwd=places["root"])
             for name, (args, _, _) in cases.items()}
    out = {}
    try:
        for name, proc in procs.items():
            stdout, stderr = proc.communicate(timeout=120)
            out[name] = (proc.returncode, stdout, stderr, cases[name][1], cases[name][2])
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return out


@pytest.mark.parametrize("case", CASES)
def test_cli_refuses_an_unwritable_output_in_one_line_before_working(cli_runs, places, case):
    code, stdout, stderr, path, reason = cli_runs[case]
    assert code == 2, (code, stderr)
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert str(path) in lines[0] and reason in lines[0] and "error" in lines[0], lines[0]
    assert stdout == ""  # failed first: no run, no sweep, no analysis printed
    # Nothing left behind: the file is still a file, nothing was created next to the outputs.
    assert places["afile"].read_text() == "not a folder\n" and not list(places["adir"].iterdir())
    assert sorted(p.name for p in places["root"].iterdir()) == ["adir", "afile", "bag"]


# --- the library behind the tools -----------------------------------------------------------

def test_output_checks_name_the_path_and_reason_and_leave_nothing_behind(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    (tmp_path / "adir").mkdir()
    expectations = [
        (lambda: check_folder(afile / "out"), afile / "out", f"{afile} is a file, not a folder"),
        (lambda: check_folder(afile), afile, "it is a file, not a folder"),
        (lambda: check_folder(PROC), PROC, "No such file or directory"),
        (lambda: make_folder(afile / "a" / "b"), afile / "a" / "b", f"{afile} is a file"),
        (lambda: make_folder(PROC), PROC, "No such file or directory"),
        (lambda: check_file(afile / "m.json"), afile / "m.json", f"{afile} is a file, not a folder"),
        (lambda: check_file(tmp_path / "adir"), tmp_path / "adir", "it is a folder"),
        (lambda: check_file(Path(f"{PROC}.json")), Path(f"{PROC}.json"), "No such file or directory"),
        (lambda: write_text(afile / "m.json", "{}"), afile / "m.json", f"{afile} is a file"),
        (lambda: write_text(tmp_path / "adir", "{}"), tmp_path / "adir", "it is a folder"),
        (lambda: write_text(Path(f"{PROC}.json"), "{}"), Path(f"{PROC}.json"), "No such file or directory"),
    ]
    for call, path, reason in expectations:
        with pytest.raises(OutputError) as info:
            call()
        text = str(info.value)
        assert isinstance(info.value, OSError) and "\n" not in text
        assert text.startswith("cannot ") and f" {path}: " in text and reason in text, text
    # The checks that succeed leave nothing behind; an existing file is not changed.
    before = afile.stat()
    assert check_folder(tmp_path / "new" / "deep" / "folder") == tmp_path / "new" / "deep" / "folder"
    assert check_file(tmp_path / "other" / "m.json") == tmp_path / "other" / "m.json"
    assert check_file(afile) == afile
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"] and not list((tmp_path / "adir").iterdir())
    assert afile.read_text() == "keep me" and afile.stat().st_mtime_ns == before.st_mtime_ns
    # And the writers work where the checks pass.
    assert write_text(tmp_path / "new" / "m.json", "{}\n").read_text() == "{}\n"
    assert make_folder(tmp_path / "made" / "here").is_dir()


def small_figure_data() -> FigureData:
    t = np.linspace(0.0, 1.0, 11)
    return FigureData(time=t, position=np.stack([t, np.cos(t), -3 + 0 * t], axis=1), speed=0.3 + 0 * t,
                      desired_speed=0.3 + 0 * t, yaw_rate=0 * t, distance=1e-3 + 0 * t,
                      rotor_thrust=np.full((11, 4), 11.0), mode=np.zeros(11, dtype=int),
                      path_points=np.stack([t, np.cos(t), -3 + 0 * t], axis=1), title="(test)")


def test_figures_name_the_folder_or_file_that_cannot_be_written(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    data = small_figure_data()
    with pytest.raises(OutputError, match=f"cannot create the figure folder {afile}/figs: {afile} is a file"):
        write_figures(data, afile / "figs")
    with pytest.raises(OutputError, match="figure folder /proc/ftquad_out: No such file"):
        write_figures(data, PROC)
    # A folder where a figure goes: the figure is named, and no figure is left open.
    out = tmp_path / "figs"
    (out / "fig2_speed.png").mkdir(parents=True)
    with pytest.raises(OutputError, match=f"cannot write the figure {out}/fig2_speed.png: Is a directory"):
        write_figures(data, out)
    assert plt.get_fignums() == []
    assert (out / "fig1_path_3d.png").stat().st_size > 0  # the ones before it were written


def test_run_report_figures_of_a_run_name_the_unwritable_folder(tmp_path):
    (tmp_path / "afile").write_text("x")
    result = simulate(Scenario.from_file(PARAMS, {"sim.duration": 0.01, "sim.engine": "numpy"}))
    with pytest.raises(OutputError, match=f"{tmp_path}/afile is a file, not a folder"):
        result_figures(result, tmp_path / "afile" / "out")
    assert [p.name for p in result_figures(result, tmp_path / "ok")][:3] == \
        ["fig1_path_3d.png", "fig2_speed.png", "fig3_yaw_rate.png"]


def test_bag_writer_names_the_path_when_the_bag_cannot_be_created_or_written(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(BagWriterError, match=f"cannot create bag directory {tmp_path}/afile/bag: "
                                             f"{tmp_path}/afile is a file, not a directory"):
        BagWriter(tmp_path / "afile" / "bag")
    with pytest.raises(BagWriterError, match="cannot create bag directory /proc/ftquad_out: No such file"):
        BagWriter(PROC)
    # The bag directory disappears while recording (as root, no chmod can make it unwritable).
    bag = BagWriter(tmp_path / "bag")
    bag.create_topic("/clock", "rosgraph_msgs/msg/Clock")
    bag.write("/clock", b"\x00\x01\x00\x00" + bytes(8), 1)
    shutil.rmtree(tmp_path / "bag")
    with pytest.raises(BagWriterError, match=f"cannot write the bag {tmp_path}/bag: .*metadata.yaml.tmp: No such file"):
        bag.flush()
    with pytest.raises(BagWriterError, match=f"cannot write the bag {tmp_path}/bag"):
        bag.close()
    bag.close()  # closed once and for all: no second attempt, no error


def test_recorder_close_reports_a_bag_it_cannot_finalize_without_raising(tmp_path):
    rs.fresh_context()
    try:
        recorder = BagRecorder(config=RecorderConfig(output=str(tmp_path / "bag")), start_parameter_services=False)
        log = rs.spy(recorder)
        shutil.rmtree(tmp_path / "bag")
        recorder.destroy_node()  # closes the bag: must not raise (it runs in the node's `finally`)
        errors = log.errors()
        assert len(errors) == 1 and f"bag {tmp_path}/bag not finalized: cannot write the bag" in errors[0][1]
    finally:
        rclpy.try_shutdown()
