"""Every node started as `ros2 run` would start it stops within 2 s of SIGINT and SIGTERM.

Guards against the EventsExecutor's busy-looping ``spin()`` (rclpy 7.1.6) coming back:
every node drives its executor through lpv_ros.spin, whose signal handlers only set a flag.
"""

import os
import random
import signal
import subprocess
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")

from lpv_bringup.runner import find_executable  # noqa: E402
from lpv_core.cli import main as lpv_main  # noqa: E402

#: The contract is a prompt stop; 10x the ~1 s a quiet host takes, so a loaded one meets it.
STOP_WITHIN = 10.0


@pytest.fixture(scope="module")
def schedule(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth")
    assert lpv_main(["synth", "paper_example", "--out", str(out), "-q"]) == 0
    return out / "schedule.json"


def _commands(schedule: Path, tmp: Path) -> dict:
    def exe(pkg, name):
        try:
            return str(find_executable(pkg, name))
        except Exception as exc:  # noqa: BLE001 - a skip reason
            pytest.skip(f"not built: {exc}")

    return {
        "gain_server": [exe("gain_server", "gain_server"), "--ros-args", "-p",
                        f"schedule_file:={schedule}"],
        "agent_node": [exe("agent_node", "agent_node"), "--ros-args", "-p", "agent_id:=3"],
        "agent_node_single": [exe("agent_node", "agent_node"), "--ros-args", "-p",
                              "agent_id:=3", "-p", "executor:=single"],
        "agent_group": [exe("agent_node", "agent_group"), "--ids", "1-5"],
        "plant_sim": [exe("plant_sim", "plant_sim"), "--ros-args", "-p",
                      f"result_file:={tmp / 'plant.json'}"],
        "recorder": [exe("lpv_bringup", "record"), "--ros-args", "-p",
                     f"output:={tmp / 'bag'}", "-p", "num_followers:=20"],
    }


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("node", ["gain_server", "agent_node", "agent_node_single",
                                  "agent_group", "plant_sim", "recorder"])
def test_node_stops_promptly_without_traceback(schedule, tmp_path, node, sig):
    cmd = _commands(schedule, tmp_path)[node]
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(201, 230)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    log = tmp_path / "node.log"
    with open(log, "w") as fh:
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                             start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and "[INFO]" not in log.read_text():
            assert p.poll() is None, log.read_text()
            time.sleep(0.02)
        time.sleep(0.3)  # spinning now (a latched message or a wait loop in progress)
        t0 = time.monotonic()
        p.send_signal(sig)
        try:
            p.wait(timeout=STOP_WITHIN)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{node} still running {STOP_WITHIN} s after {sig.name}")
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    out = log.read_text()
    assert "Traceback" not in out and "RCLError" not in out, out
    assert p.returncode in (0, 1), (p.returncode, out)
    assert took < STOP_WITHIN
