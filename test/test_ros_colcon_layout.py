"""colcon builds the three packages into the layout ``ros2 run`` expects (colcon from PyPI, this venv).

Builds into a temporary workspace (about 20–40 s) and checks, for every console script of the
three setup.py files, ``install/<pkg>/lib/<pkg>/<exe>`` with the venv's python as shebang; the
ament index marker; ``share/<pkg>/package.xml``; and ``share/<pkg>/config/*.yaml``. The node
executables are then started from the install (as ``ros2 run`` would) with an invalid parameter
and must exit with status 2 naming it.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import _ros_support  # noqa: F401  (ROS environment)
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ftquad_msgs_py", "ftquad_sim", "ftquad_control")
COLCON = Path(sys.executable).parent / "colcon"
#: The node executables of this suite, started from the install.
NODE_EXECUTABLES = (("ftquad_sim", "plant_simulator"), ("ftquad_sim", "fault_manager"),
                    ("ftquad_control", "path_follower"))

pytestmark = pytest.mark.skipif(not COLCON.exists(), reason="colcon is not installed in this venv "
                                                           "(pip install -r requirements-colcon.txt)")


def console_scripts(package: str) -> list[str]:
    """Executable names of ``entry_points['console_scripts']`` in <package>/setup.py."""
    tree = ast.parse((ROOT / package / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "entry_points":
            scripts = ast.literal_eval(node.value).get("console_scripts", [])
            return [s.split("=")[0].strip() for s in scripts]
    return []


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    ws = tmp_path_factory.mktemp("colcon_ws")
    env = dict(os.environ)
    proc = subprocess.run(
        [str(COLCON), "--log-base", str(ws / "log"), "build", "--base-paths", *PACKAGES,
         "--build-base", str(ws / "build"), "--install-base", str(ws / "install")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    yield ws / "install"
    shutil.rmtree(ws, ignore_errors=True)


def test_every_console_script_is_installed_where_ros2_run_looks(install):
    venv_python = Path(sys.executable)
    found = 0
    for pkg in PACKAGES:
        for exe in console_scripts(pkg):
            path = install / pkg / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), f"{pkg}: {exe} not at {path}"
            shebang = path.read_text().splitlines()[0]
            assert shebang.startswith("#!") and Path(shebang[2:].split()[0]).parent == venv_python.parent, shebang
            found += 1
    assert found >= 4  # at least plant_simulator, fault_manager, path_follower, ftquad_run


def test_ament_index_package_xml_and_config_are_installed(install):
    configs = sorted(p.name for p in (ROOT / "config").glob("*.yaml"))
    for pkg in PACKAGES:
        assert (install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file()
        assert (install / pkg / "share" / pkg / "package.xml").is_file()
    for pkg in ("ftquad_sim", "ftquad_control"):
        installed = sorted(p.name for p in (install / pkg / "share" / pkg / "config").glob("*.yaml"))
        assert installed == configs
        for name in configs:
            assert (install / pkg / "share" / pkg / "config" / name).read_text() == (ROOT / "config" / name).read_text()


def test_installed_node_executables_run_and_validate_their_parameters(install, tmp_path):
    site = sorted(str(p) for p in install.glob("*/lib/python3*/site-packages"))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*site, env.get("PYTHONPATH", "")])
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(install / p) for p in PACKAGES] +
                                               [env.get("AMENT_PREFIX_PATH", "")])
    params = install / "ftquad_control" / "share" / "ftquad_control" / "config" / "paper.yaml"
    for pkg, exe in NODE_EXECUTABLES:
        proc = subprocess.run([str(install / pkg / "lib" / pkg / exe), "--ros-args", "--params-file", str(params),
                               "-p", "sim.step:=0.5"], env=env, capture_output=True, text=True, timeout=120,
                              cwd=tmp_path)
        assert proc.returncode == 2, f"{exe}: {proc.stdout[-2000:]}{proc.stderr[-2000:]}"
        assert f"{exe}: invalid parameters: sim.step" in proc.stderr
    proc = subprocess.run([str(install / "ftquad_control" / "lib" / "ftquad_control" / "ftquad_run"), "--help"],
                          env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0 and "--in-process" in proc.stdout
