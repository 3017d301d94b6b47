"""Every node started as `ros2 run` would start it stops promptly on SIGINT and SIGTERM.

Guards against the EventsExecutor's busy-looping ``spin()`` (rclpy 7.1.6) coming back:
every node drives its executor through lpv_ros.spin, whose signal handlers only set a flag.
A signal while a node is still starting is kept too (every executable listens on its
first line, lpv_core.stop_request), with SIGINT inherited ignored as a background job of
a script gets it.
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


def exe_or_skip(pkg: str, name: str) -> str:
    """The node executable ``ros2 run pkg name`` starts (a skip if it is not built)."""
    try:
        return str(find_executable(pkg, name))
    except Exception as exc:  # noqa: BLE001 - a skip reason
        pytest.skip(f"not built: {exc}")


def _commands(schedule: Path, tmp: Path) -> dict:
    exe = exe_or_skip
    return {
        "gain_server": [exe("gain_server", "gain_server"), "--ros-args", "-p",
                        f"schedule_file:={schedule}"],
        "agent_node": [exe("agent_node", "agent_node"), "--ros-args", "-p", "agent_id:=3"],
        "agent_node_single": [exe("agent_node", "agent_node"), "--ros-args", "-p",
                              "agent_id:=3", "-p", "executor:=single"],
        "agent_group": [exe("agent_node", "agent_group"), "--ids", "1-5"],
        "plant_sim": [exe("plant_sim", "plant_sim"), "--ros-args", "-p",
                      f"result_file:={tmp / 'plant.json'}"],
        "recorder": [exe("lpv_recorder", "record"), "--ros-args", "-p",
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


def _ignore_sigint() -> None:
    # as a background job of a non-interactive shell starts it (POSIX): SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _leftovers(marker: str) -> list[str]:
    """Command lines of live processes naming ``marker`` (a run's folder)."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if proc.name.isdigit() and int(proc.name) != os.getpid() and marker in cmd:
            found.append(cmd)
    return found


EARLY = [0.1, 0.3, 0.6, 1.0]


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (its executable's first line ran)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (int(sig) - 1) & 1)
    except (OSError, ValueError):
        pass
    return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("node", ["gain_server", "agent_node", "agent_group", "plant_sim",
                                  "recorder", "lpv_run"])
def test_a_signal_while_starting_is_not_lost(schedule, tmp_path, node, sig):
    """SIGINT/SIGTERM 0.1-1.0 s after start (imports, set-up) stops the node all the same.

    Started as a background job of a non-interactive shell starts it, with SIGINT
    ignored: before the executable's first line listened (lpv_core.stop_request) such a
    SIGINT was dropped and the node ran on.  The signal goes out at the given time, but
    not before that first line has run (the process catches SIGINT, /proc/PID/status): a
    loaded host may take longer than 0.3 s to start the interpreter, and what comes
    before the first line meets the inherited disposition (docs/faults.md).  At 0.1 s
    the process starts with SIGINT at its default and may get it while Python starts
    (Python's own KeyboardInterrupt): it must stop, nothing more.
    """
    for at in EARLY:
        run_dir = tmp_path / f"{node}_{sig.name}_{at}"
        run_dir.mkdir()
        if node == "lpv_run":
            cmd = [exe_or_skip("lpv_core", "lpv"), "run", "paper_example", "--horizon", "0.2",
                   "--out", str(run_dir), "--no-record", "-q"]
        else:
            cmd = _commands(schedule, run_dir)[node]
        env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(201, 230)),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
        log = run_dir / "node.log"
        with open(log, "w") as fh:
            t0 = time.monotonic()
            p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                 cwd=run_dir, preexec_fn=_ignore_sigint if at > 0.1 else None)
        try:
            if at > 0.1:  # the first line has run (a loaded host may take longer than `at`)
                until = time.monotonic() + STOP_WITHIN
                while not _catches(p.pid, signal.SIGINT) and time.monotonic() < until \
                        and p.poll() is None:
                    time.sleep(0.005)
            time.sleep(max(0.0, at - (time.monotonic() - t0)))
            p.send_signal(sig)
            try:
                p.wait(timeout=STOP_WITHIN)
            except subprocess.TimeoutExpired:
                pytest.fail(f"{node} still running {STOP_WITHIN} s after {sig.name} sent "
                            f"{at} s after its start:\n{log.read_text()[-2000:]}")
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        out = log.read_text()
        if at > 0.1:  # at 0.1 s Python may still be starting: its own KeyboardInterrupt
            assert "Traceback" not in out, (at, out[-3000:])
        ok = {0, 1, 130, 143} | ({-int(sig)} if at <= 0.1 or node == "lpv_run" else set())
        assert p.returncode in ok, (at, p.returncode, out[-2000:])
        deadline = time.monotonic() + STOP_WITHIN  # the nodes lpv run had started die too
        while _leftovers(str(run_dir)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _leftovers(str(run_dir)), (at, _leftovers(str(run_dir)))


@pytest.mark.parametrize("pkg, exe, table", [
    ("plant_sim", "plant_sim", "plant_sim.plant_sim_node:PARAMETERS"),
    ("agent_node", "agent_node", "agent_node.agent_node:PARAMETERS"),
    ("gain_server", "gain_server", "gain_server.gain_server_node:PARAMETERS"),
    ("lpv_recorder", "record", "lpv_recorder.recorder:PARAMETERS")])
def test_help_prints_the_parameters_instead_of_starting(pkg, exe, table):
    """Issue: `ros2 run plant_sim plant_sim --help` started the plant.  Every node prints
    every parameter it declares (the same table) and exits 0 without starting."""
    import importlib

    module, _, name = table.partition(":")
    params = getattr(importlib.import_module(module), name)
    r = subprocess.run([exe_or_skip(pkg, exe), "--help"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: ros2 run {pkg} {exe}") and "[INFO]" not in r.stdout
    for row in params:  # lpv_ros.params.Param rows, or (name, default, text) tuples
        pname = getattr(row, "name", None) or row[0]
        assert f"  {pname} (" in r.stdout, (pname, r.stdout)


def test_the_recorders_former_name_runs_the_same_node():
    """`ros2 run lpv_bringup record` (the name before lpv_recorder) still runs the recorder:
    its `--help` is lpv_recorder's, word for word."""
    new = subprocess.run([exe_or_skip("lpv_recorder", "record"), "--help"],
                         capture_output=True, text=True, timeout=120)
    old = subprocess.run([exe_or_skip("lpv_bringup", "record"), "--help"],
                         capture_output=True, text=True, timeout=120)
    assert old.returncode == 0 and new.returncode == 0, old.stderr + new.stderr
    assert old.stdout == new.stdout and "ros2 run lpv_recorder record" in old.stdout
