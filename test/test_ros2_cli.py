"""The nodes as a ROS user drives them: ``ros2 run``, ``ros2 node``, ``ros2 topic echo``, ``ros2 param``,
``ros2 service call`` with the real ROS 2 Jazzy command line (../shared/ros2cli).

One colcon build (shared with test_ros_launch.py) and one running system for the module: the plant
simulator, the fault manager, the path follower and the markers node, each started with
``ros2 run PKG EXE --ros-args --params-file FILE`` from the colcon install, on a long lockstep
scenario whose scheduled fault lies beyond the test's reach (fault.time = 1000 s), so the fault it
sees is the one the test injects through the service. Skipped where ../shared/ros2cli is absent.
"""

from __future__ import annotations

import _ros2cli_support as cli
import pytest
import yaml

pytestmark = cli.needs_ros2cli

NODES = (("ftquad_sim", "fault_manager"), ("ftquad_control", "path_follower"), ("ftquad_control", "markers"),
         ("ftquad_sim", "plant_simulator"))


class System:
    def __init__(self, work, params):
        self.work, self.params = work, params
        self.domain = cli.domain(2)
        self.log = work / "log"
        self.procs = {}

    def ros2(self, args: str, timeout: float = 60.0):
        return cli.run("ros2 " + args, self.domain, self.log, timeout=timeout)

    def echo_once(self, topic: str, type_name: str) -> dict:
        """The first message ``ros2 topic echo --once`` prints, as YAML (echo's notes about lost
        messages, printed before it, left out)."""
        proc = self.ros2(f"topic echo --once {topic} {type_name}")
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        lines = [line for line in proc.stdout.splitlines()
                 if not line.startswith(("A message was lost", "\t"))]  # echo's QoS note
        return yaml.safe_load("\n".join(lines[:lines.index("---")]))

    def output(self, exe: str) -> str:
        return (self.work / f"{exe}.log").read_text()


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    cli.env_file()  # the build, before anything starts
    work = tmp_path_factory.mktemp("ros2_cli")
    data = yaml.safe_load((cli.ROOT / "config" / "paper.yaml").read_text())
    body = data["/**"]["ros__parameters"]
    body["sim"]["duration"] = 3600.0  # runs for the whole module
    body["sim"]["engine"] = "numpy"  # no numba compile in the fresh prefix
    body["fault"]["time"] = 1000.0  # the schedule never fires here: the test injects
    params = work / "cli.yaml"
    params.write_text(yaml.safe_dump(data))
    sys_ = System(work, params)
    try:
        for pkg, exe in NODES:
            sys_.procs[exe] = cli.start(f"ros2 run {pkg} {exe} --ros-args --params-file {params}", sys_.domain,
                                        sys_.log, work, work / f"{exe}.log")
        yield sys_
    finally:
        status = {exe: cli.stop(proc) for exe, proc in sys_.procs.items()}
        cli.run("ros2 daemon stop", sys_.domain, sys_.log, timeout=30)
    # Ctrl-C ends each node cleanly (what a user sees after ^C)
    assert all(code in (0, -2, 130) for code in status.values()), status


def test_ros2_run_starts_each_node_with_its_params_file(system):
    proc = system.ros2("node list --no-daemon --spin-time 5")
    names = set(proc.stdout.split())
    assert {"/plant_simulator", "/fault_manager", "/path_follower", "/markers"} <= names, proc.stdout + proc.stderr
    for exe, p in system.procs.items():
        assert p.poll() is None, (exe, system.output(exe)[-2000:])
    assert "scenario 'paper': 1800000 ticks of 0.002 s (3600.0 s), lockstep" in system.output("plant_simulator")
    assert "schedule: M2 health 0.0 at 1000.0 s" in system.output("fault_manager")


def test_topic_echo_once_odometry_rotor_thrust_and_markers(system):
    odom = system.echo_once("/ftquad/odom", "nav_msgs/msg/Odometry")
    assert odom["header"]["frame_id"] == "odom_ned" and odom["child_frame_id"] == "base_link_frd"
    p = odom["pose"]["pose"]["position"]
    assert abs(p["x"]) < 1.0 and 0.5 < p["y"] < 1.5 and abs(p["z"]) < 4.0  # near the start (0, 0.9, 0) → curve
    q = odom["pose"]["pose"]["orientation"]
    assert abs(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2 - 1.0) < 1e-9

    thrust = system.echo_once("/ftquad/rotor_thrust", "sensor_msgs/msg/JointState")
    assert thrust["header"]["frame_id"] == "base_link_frd" and thrust["name"] == ["m1", "m2", "m3", "m4"]
    assert len(thrust["effort"]) == 4 and all(5.0 < f < 20.0 for f in thrust["effort"])  # four rotors ≈ m g / 4

    markers = system.echo_once("/ftquad/markers", "visualization_msgs/msg/MarkerArray")
    kinds = {(m["ns"], m["id"]): m for m in markers["markers"]}
    assert all(m["header"]["frame_id"] == "odom_ned" for m in markers["markers"])
    assert {("body", 0), ("arms", 0), ("rotors", 1), ("rotors", 4), ("thrust", 0), ("path", 0)} <= set(kinds)
    assert kinds[("failed_rotor", 0)]["action"] == 2  # DELETE: no rotor has failed yet


def test_param_get_and_set_a_live_parameter_and_a_refused_one(system):
    got = system.ros2("param get --no-daemon --timeout 10 /plant_simulator sim.real_time_factor")
    assert got.stdout.strip() == "Double value is: 1.0", got.stdout + got.stderr
    done = system.ros2("param set --no-daemon --timeout 10 /plant_simulator sim.real_time_factor 2.5")
    assert done.stdout.strip() == "Set parameter successful", done.stdout + done.stderr
    got = system.ros2("param get --no-daemon --timeout 10 /plant_simulator sim.real_time_factor")
    assert got.stdout.strip() == "Double value is: 2.5", got.stdout + got.stderr

    refused = system.ros2("param set --no-daemon --timeout 10 /plant_simulator vehicle.mass 3.0")
    assert ("Setting parameter failed: vehicle.mass: read at startup only by plant_simulator"
            in refused.stderr), refused.stdout + refused.stderr
    refused = system.ros2("param set --no-daemon --timeout 10 /plant_simulator sim.real_time_factor 0.0")
    assert "sim.real_time_factor: must be a finite number > 0, got 0.0" in refused.stderr, refused.stderr
    refused = system.ros2("param set --no-daemon --timeout 10 /markers markers.rate -1.0")
    assert "Setting parameter failed" in refused.stderr and "markers.rate" in refused.stderr, refused.stderr
    got = system.ros2("param get --no-daemon --timeout 10 /plant_simulator vehicle.mass")
    assert got.stdout.strip() == "Double value is: 4.493", got.stdout + got.stderr


def test_service_call_injects_the_fault(system):
    call = system.ros2("service call /fault_manager/inject std_srvs/srv/Trigger", timeout=90)
    assert call.returncode == 0, call.stdout + call.stderr
    assert "success=True" in call.stdout and "M2 health 0.0 will be injected at the next tick" in call.stdout
    # the latched fault status says so from the next tick on (echo takes the latest sample)
    values = {}
    for _ in range(10):
        status = system.echo_once("/ftquad/fault_status", "diagnostic_msgs/msg/DiagnosticArray")
        values = {kv["key"]: kv["value"] for kv in status["status"][0]["values"]}
        if values["injected_rotor"] == "2":
            break
    assert values["injected_rotor"] == "2" and values["injected_health"] == "0.0", values
    assert values["announced_rotor"] == "2" and float(values["injected_time"]) < 1000.0
    assert "rotor health from t =" in system.output("plant_simulator")
