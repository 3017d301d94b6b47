"""The ros2 stand-in's graph verbs (tools/ros2 -> lpv_ros.introspect) against a live network.

Issue 31: a pip-only venv has no ros2cli, so `ros2 node list` and `ros2 topic ...` were
missing.  A small network runs in one subprocess on a private ROS domain (localhost
discovery): ``rho_pub`` publishes lpv_msgs/SchedulingParameter on /rho at RATE_HZ,
``/team/rho_listener`` subscribes to it, ``latch_pub`` publishes one sample on /latched,
transient-local, and ``_hidden_helper`` is a hidden node.  Each verb runs as the shim
subprocess; its output is checked line by line in ros2cli's format.

Nothing here asserts wall-clock speed: the waits end on events with a hang guard, a
verb whose output depends on DDS discovery is run again (at most DISCOVERY_ATTEMPTS
times) if the graph had not filled in time, and the measured rate is only required to
be within a factor of 3 of the publisher's.
"""

from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import threading
from collections.abc import Callable
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
pytest.importorskip("lpv_msgs.msg", reason="lpv_msgs is not built (tools/setup.sh)")
introspect = pytest.importorskip("lpv_ros.introspect", reason="lpv_ros is not built")

ROOT = Path(__file__).resolve().parents[1]
SHIM = ROOT / "tools" / "ros2"
#: The publisher's rate on /rho [Hz].
RATE_HZ = 50.0
#: Hang guard of every wait here [s]: only a hung process reaches it.
HANG_SECONDS = 120.0
#: Runs of a discovery-dependent verb before its output is judged.
DISCOVERY_ATTEMPTS = 3

NETWORK = textwrap.dedent(f"""
    import signal, sys
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from lpv_msgs.msg import SchedulingParameter

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    pub_node = rclpy.create_node("rho_pub")
    listener = rclpy.create_node("rho_listener", namespace="/team")
    latch_node = rclpy.create_node("latch_pub")
    hidden = rclpy.create_node("_hidden_helper")
    pub = pub_node.create_publisher(SchedulingParameter, "rho", 10)
    listener.create_subscription(SchedulingParameter, "/rho", lambda m: None, 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    latch_node.create_publisher(SchedulingParameter, "latched", latched).publish(
        SchedulingParameter(rho=-0.75, rho_dot=2.0, step=7))
    step = [0]

    def tick():
        msg = SchedulingParameter(rho=0.25, rho_dot=-1.5e-05, step=step[0])
        msg.stamp.sec, msg.stamp.nanosec = 3, 500
        pub.publish(msg)
        step[0] += 1

    pub_node.create_timer(1.0 / {RATE_HZ}, tick)
    executor = SingleThreadedExecutor()
    for node in (pub_node, listener, latch_node, hidden):
        executor.add_node(node)
    print("ready", flush=True)
    while not stop:
        executor.spin_once(timeout_sec=0.05)
    rclpy.try_shutdown()
""")


def _domain() -> int:
    """A ROS domain in 1-200 no participant of this host uses (reserved for this module)."""
    try:
        from lpv_bringup.domain import pick_free_domain
    except ImportError:
        return random.randint(1, 200)
    return pick_free_domain(range(1, 201))[0]


@pytest.fixture(scope="module")
def env() -> dict:
    """The environment of the network and of every shim: a private domain, localhost."""
    return dict(os.environ, ROS_DOMAIN_ID=str(_domain()),
                ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", LPV_ROS2_SHIM_ONLY="1")


@pytest.fixture(scope="module")
def network(env: dict):
    """The small network of the module docstring, running until the module's tests end."""
    proc = subprocess.Popen([sys.executable, "-c", NETWORK], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    timer = threading.Timer(HANG_SECONDS, proc.kill)  # hang guard of the readiness wait
    timer.start()
    try:
        first = proc.stdout.readline()
    finally:
        timer.cancel()
    if first.strip() != "ready":
        proc.kill()
        pytest.fail(f"the network did not start: {first!r} {proc.communicate()[1]}")
    yield proc
    proc.terminate()
    try:
        proc.wait(timeout=HANG_SECONDS)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def ros2(env: dict, *args: str) -> subprocess.CompletedProcess:
    """Run the shim with ``args`` to its end; its output as text."""
    return subprocess.run([sys.executable, str(SHIM), *args], env=env, capture_output=True,
                          text=True, timeout=HANG_SECONDS, check=False)


def ros2_until(env: dict, done: Callable[[subprocess.CompletedProcess], bool],
               *args: str) -> subprocess.CompletedProcess:
    """Run the shim until ``done(result)`` (discovery may miss a node); the last result."""
    for _ in range(DISCOVERY_ATTEMPTS):
        r = ros2(env, *args)
        if done(r):
            break
    return r


def no_traceback(r: subprocess.CompletedProcess | str) -> bool:
    """True if the stderr (or text) shows no Python traceback."""
    text = r if isinstance(r, str) else r.stderr
    return "Traceback" not in text


def test_node_list_shows_the_network_s_nodes_sorted_hidden_ones_with_a(env, network):
    r = ros2_until(env, lambda r: "/team/rho_listener" in r.stdout.split(), "node", "list")
    assert r.returncode == 0, r.stderr
    names = r.stdout.split("\n")[:-1]
    assert {"/rho_pub", "/team/rho_listener", "/latch_pub"} <= set(names), r.stdout
    assert names == sorted(names) and all(n.startswith("/") for n in names)
    assert not any("/_" in n for n in names), "hidden nodes are listed without -a"

    r = ros2_until(env, lambda r: "/_hidden_helper" in r.stdout.split(), "node", "list", "-a")
    assert r.returncode == 0, r.stderr
    everything = r.stdout.split()
    assert "/_hidden_helper" in everything and "/rho_pub" in everything
    assert f"/_ros2cli_{os.getpid()}" not in everything  # the shim's node has its own pid
    assert any(re.fullmatch(r"/_ros2cli_\d+", n) for n in everything), everything

    r = ros2_until(env, lambda r: r.stdout.strip().isdigit() and int(r.stdout) >= 3,
                   "node", "list", "-c")
    assert r.returncode == 0 and int(r.stdout) >= 3, (r.stdout, r.stderr)


def test_topic_list_shows_topics_and_with_t_their_types(env, network):
    r = ros2_until(env, lambda r: "/rho" in r.stdout.split(), "topic", "list")
    assert r.returncode == 0, r.stderr
    topics = r.stdout.split("\n")[:-1]
    assert {"/rho", "/latched", "/rosout", "/parameter_events"} <= set(topics), r.stdout
    assert topics == sorted(topics)

    r = ros2_until(env, lambda r: "/rho [" in r.stdout, "topic", "list", "-t")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.split("\n")[:-1]
    assert "/rho [lpv_msgs/msg/SchedulingParameter]" in lines, r.stdout
    assert "/rosout [rcl_interfaces/msg/Log]" in lines
    for line in lines:
        assert re.fullmatch(r"/\S* \[[\w/]+(, [\w/]+)*\]", line), line


def test_topic_info_counts_and_verbose_endpoints(env, network):
    r = ros2_until(env, lambda r: "Subscription count: 1" in r.stdout, "topic", "info", "/rho")
    assert r.returncode == 0, r.stderr
    assert r.stdout == ("Type: lpv_msgs/msg/SchedulingParameter\n"
                        "Publisher count: 1\nSubscription count: 1\n")

    r = ros2_until(env, lambda r: "Node namespace: /team" in r.stdout, "topic", "info", "rho",
                   "-v")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.startswith("Type: lpv_msgs/msg/SchedulingParameter\n\nPublisher count: 1\n\n")
    publishers, _, subscriptions = out.partition("Subscription count: 1\n\n")
    assert subscriptions, out
    for block, node, ns, kind in ((publishers, "rho_pub", "/", "PUBLISHER"),
                                  (subscriptions, "rho_listener", "/team", "SUBSCRIPTION")):
        assert f"Node name: {node}\nNode namespace: {ns}\n" in block, out
        assert "Topic type: lpv_msgs/msg/SchedulingParameter\n" in block
        assert f"Endpoint type: {kind}\n" in block
        assert re.search(r"^GID: [0-9a-f]{2}(\.[0-9a-f]{2})+$", block, re.M), block
        assert "QoS profile:\n  Reliability: RELIABLE\n" in block
        assert "  Durability: VOLATILE\n" in block


def test_echo_once_prints_the_message_as_yaml_and_a_separator(env, network):
    r = ros2_until(env, lambda r: r.returncode == 0, "topic", "echo", "--once", "/rho")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.split("\n")
    assert lines[:5] == ["stamp:", "  sec: 3", "  nanosec: 500", "rho: 0.25",
                         "rho_dot: -1.5e-05"], r.stdout
    assert re.fullmatch(r"step: \d+", lines[5]) and lines[6:] == ["---", ""], r.stdout

    r = ros2(env, "topic", "echo", "--once", "--field", "stamp", "/rho",
             "lpv_msgs/msg/SchedulingParameter")
    assert (r.returncode, r.stdout) == (0, "sec: 3\nnanosec: 500\n---\n"), r.stderr
    r = ros2(env, "topic", "echo", "--once", "--field", "rho", "/rho")
    assert (r.returncode, r.stdout) == (0, "0.25\n---\n"), r.stderr


def test_echo_matches_a_latched_publisher_and_takes_the_short_type(env, network):
    """The QoS follows the publisher (transient-local): the one sample comes."""
    r = ros2_until(env, lambda r: r.returncode == 0, "topic", "echo", "--once", "/latched",
                   "lpv_msgs/SchedulingParameter")
    assert r.returncode == 0, r.stderr
    assert r.stdout == ("stamp:\n  sec: 0\n  nanosec: 0\nrho: -0.75\nrho_dot: 2.0\n"
                        "step: 7\n---\n")


def _stream(env: dict, *args: str, until: Callable[[list[str]], bool]) -> tuple[int, list, str]:
    """Start a streaming verb, read lines until ``until(lines)``, SIGINT it; its results."""
    proc = subprocess.Popen([sys.executable, str(SHIM), *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    timer = threading.Timer(HANG_SECONDS, proc.kill)
    timer.start()
    lines: list[str] = []
    try:
        while not until(lines):
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=HANG_SECONDS)
    finally:
        timer.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, lines + rest.splitlines(), err


def test_hz_prints_ros2cli_s_rate_lines_near_the_publisher_s_rate(env, network):
    def two_reports(lines: list[str]) -> bool:
        return sum(line.startswith("average rate: ") for line in lines) >= 2 and \
            lines[-1].startswith("\tmin: ")

    code, lines, err = _stream(env, "topic", "hz", "/rho", "--window", "40", until=two_reports)
    assert code == 130 and no_traceback(err), err  # Ctrl-C: 128 + SIGINT, no traceback
    rates = [line for line in lines if line.startswith("average rate: ")]
    assert len(rates) >= 2, (lines, err)
    for i, line in enumerate(lines):
        if line.startswith("average rate: "):
            assert re.fullmatch(r"average rate: \d+\.\d{3}", line), line
            stats = re.fullmatch(r"\tmin: (\d+\.\d{3})s max: (\d+\.\d{3})s "
                                 r"std dev: \d+\.\d{5}s window: (\d+)", lines[i + 1])
            assert stats, lines[i + 1]
            assert float(stats[1]) <= float(stats[2]) and 1 <= int(stats[3]) <= 40
            rate = float(line.split(": ")[1])
            assert RATE_HZ / 3 < rate < RATE_HZ * 3, line  # a loaded host: loose on purpose


def test_echo_streams_until_ctrl_c_then_exits_130_without_traceback(env, network):
    code, lines, err = _stream(env, "topic", "echo", "/rho",
                               until=lambda lines: lines.count("---") >= 2)
    assert code == 130 and no_traceback(err), err
    assert lines.count("---") >= 2 and lines[0] == "stamp:", lines


def test_bad_input_is_one_line_on_stderr_and_status_1_or_2(env, network):
    quick = ("--spin-time", "0.3")  # the answer does not depend on what is discovered
    cases = [
        (("topic", "info", "/no_such_topic", *quick), 1, "Unknown topic '/no_such_topic'"),
        (("topic", "echo", "/no_such_topic", *quick), 1, "Could not determine the type"),
        (("topic", "hz", "/no_such_topic", *quick), 1, "Could not determine the type"),
        (("topic", "echo", "/rho", "no_such_pkg/msg/Nothing", *quick), 1,
         "The passed message type is invalid"),
        (("topic", "echo", "/rho", "not a type", *quick), 1, "The passed message type is invalid"),
        (("topic", "echo", "/rho", "lpv_msgs/msg/SchedulingParameter", "--field", "nope"), 1,
         "Invalid field 'nope'"),
        (("topic", "pub", "/rho"), 2, "the verb 'pub' is not available here"),
        (("topic", "hz", "/rho", "--window", "0"), 2, "value must be a positive integer"),
        (("bag", "record"), 2, "the verb 'bag' is not available here"),
    ]
    for args, code, text in cases:
        r = ros2(env, *args)
        assert r.returncode == code, (args, r.stdout, r.stderr)
        assert text in r.stderr and no_traceback(r), (args, r.stderr)
        if code == 1:
            assert r.stderr.count("\n") == 1 and r.stdout == "", (args, r.stdout, r.stderr)


def test_the_shim_runs_without_rclpy_for_run_and_help():
    """`ros2 run` and the help need the standard library only (here: no site-packages)."""
    r = subprocess.run([sys.executable, "-S", str(SHIM), "run", "--help"], text=True,
                       capture_output=True, env=dict(os.environ, LPV_ROS2_SHIM_ONLY="1"),
                       timeout=HANG_SECONDS, check=False)
    assert r.returncode == 0 and r.stdout.startswith("usage: ros2 run"), r.stderr
    r = subprocess.run([sys.executable, "-S", str(SHIM), "--help"], text=True,
                       capture_output=True, env=dict(os.environ, LPV_ROS2_SHIM_ONLY="1"),
                       timeout=HANG_SECONDS, check=False)
    assert r.returncode == 0
    for verb in ("ros2 run", "ros2 node list", "ros2 topic list", "ros2 topic info",
                 "ros2 topic echo", "ros2 topic hz"):
        assert verb in r.stdout, verb


def test_without_the_workspace_the_graph_verbs_say_so_in_one_line(tmp_path):
    """No lpv_ros on the path: one line, status 1, no traceback."""
    paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
             if p and not (Path(p) / "lpv_ros").is_dir()]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(paths), LPV_ROS2_SHIM_ONLY="1")
    r = subprocess.run([sys.executable, str(SHIM), "node", "list"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=HANG_SECONDS, check=False)
    if r.returncode == 0:
        pytest.skip("lpv_ros is importable without PYTHONPATH here (installed into the venv)")
    assert r.returncode == 1 and no_traceback(r), r.stderr
    assert r.stderr.count("\n") == 1 and "cannot load lpv_ros.introspect" in r.stderr


def _fake_ros2(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True)
    exe = folder / "ros2"
    exe.write_text(text)
    exe.chmod(0o755)
    return exe


def test_a_real_ros2_on_path_or_an_importable_ros2cli_runs_instead(tmp_path):
    """The stand-in steps aside for the real ros2; a copy of itself on PATH is no real one."""
    real = _fake_ros2(tmp_path / "ros" / "bin", "#!/bin/sh\necho \"real ros2 $*\"\n")
    base = {k: v for k, v in os.environ.items() if k != "LPV_ROS2_SHIM_ONLY"}
    path = os.pathsep.join([str(real.parent), base.get("PATH", "")])
    r = subprocess.run([sys.executable, str(SHIM), "node", "list", "-a"], text=True,
                       capture_output=True, env=dict(base, PATH=path), timeout=HANG_SECONDS,
                       check=False)
    assert (r.returncode, r.stdout) == (0, "real ros2 node list -a\n"), r.stderr

    r = subprocess.run([sys.executable, str(SHIM), "--help"], text=True, capture_output=True,
                       env=dict(base, PATH=path, LPV_ROS2_SHIM_ONLY="1"),
                       timeout=HANG_SECONDS, check=False)
    assert r.returncode == 0 and "Minimal ros2" in r.stdout  # the override keeps the shim

    copy = _fake_ros2(tmp_path / "venv" / "bin", SHIM.read_text())
    pkg = tmp_path / "site" / "ros2cli"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "cli.py").write_text("import sys\n\ndef main():\n"
                                "    print('ros2cli', sys.argv[0], *sys.argv[1:])\n"
                                "    return 0\n")
    env = dict(base, PATH=os.pathsep.join([str(copy.parent), base.get("PATH", "")]),
               PYTHONPATH=os.pathsep.join([str(pkg.parent), base.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, str(SHIM), "topic", "list"], text=True,
                       capture_output=True, env=env, timeout=HANG_SECONDS, check=False)
    assert (r.returncode, r.stdout) == (0, "ros2cli ros2 topic list\n"), r.stderr


def test_yaml_of_nested_messages_arrays_and_strings_is_ros2cli_s():
    """Block style, fields in order, nested messages indented, arrays one ``- x`` a line."""
    from lpv_msgs.msg import AgentGains, GainSchedule

    g = GainSchedule(scenario="paper example", n=2, design_points=[-1.0, 1.0], mode="")
    g.agents = [AgentGains(id=1, neighbors=[0], pinned=True, gains=[0.5, 1e-07])]
    text = introspect.message_to_yaml(g)
    assert text.startswith("stamp:\n  sec: 0\n  nanosec: 0\nscenario: paper example\n"
                           "scenario_hash: ''\nn: 2\n")
    assert "design_points:\n- -1.0\n- 1.0\ncorner_points: []\nmode: ''\n" in text
    assert ("agents:\n- id: 1\n  neighbors:\n  - 0\n  pinned: true\n  vartheta: 0.0\n"
            "  rho_grid: []\n  gains:\n  - 0.5\n  - 1.0e-07\ndigest: ''\n") in text
    assert text.endswith("signature: ''\nproof: ''\n")

    g.proof = "x" * 130
    g.design_points = [float(k) for k in range(130)]
    cut = introspect.message_to_yaml(g, truncate_length=128)
    assert f"proof: {'x' * 128}...\n" in cut
    assert "- 127.0\n- '...'\ncorner_points" in cut
    short = introspect.message_to_yaml(g, no_arr=True, no_str=True)
    assert "design_points: '<sequence type: double, length: 130>'\n" in short
    assert "proof: '<string length: <130>>'\n" in short
