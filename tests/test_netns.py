"""The network across hosts: `lpv run --hosts K` on network namespaces (lpv_bringup.netns).

The helpers' logic runs everywhere; the live runs need root and `ip` (they skip with the
reason otherwise) and the ROS workspace.  CI is root and has `ip`: they run there.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
netns = pytest.importorskip("lpv_bringup.netns",
                            reason="lpv_bringup is not built (tools/setup.sh)")

OK, WHY = netns.available()
needs_netns = pytest.mark.skipif(not OK, reason=f"no network namespaces here: {WHY}")


needs_ros = pytest.mark.nodes


def _ours() -> list[str]:
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    return [ln.split()[0] for ln in r.stdout.splitlines()
            if ln.startswith(f"{netns.PREFIX}-{os.getpid()}-")]


# ----------------------------------------------------------------------------- helpers
def test_gaps_per_agent_runs_and_longest():
    missed = {"3": [2], "4": [2, 5], "5": [2, 5], "9": [5]}
    g = netns.gaps_per_agent(missed, h=0.005)
    assert g["2"]["gaps"] == [[3, 5]] and g["2"]["longest_steps"] == 3
    assert g["2"]["longest_seconds"] == pytest.approx(0.015)
    assert g["5"]["gaps"] == [[4, 5], [9, 9]] and g["5"]["late_steps"] == 3
    assert netns.gaps_per_agent({}) == {} and netns.gaps_per_agent(None) == {}


def test_placement_spreads_followers_without_spanning_hosts():
    assert [netns.host_of_agent(i, 20, 3) for i in (1, 10, 11, 20)] == [1, 1, 2, 2]
    assert netns.agent_groups(20, 3, 0) == [(1, 1, 10), (2, 11, 20)]
    assert netns.agent_groups(20, 3, 4) == [(1, 1, 4), (1, 5, 8), (1, 9, 10),
                                            (2, 11, 14), (2, 15, 18), (2, 19, 20)]
    assert netns.agent_groups(5, 4, 1) == [(1, 1, 1), (1, 2, 2), (2, 3, 3), (2, 4, 4),
                                           (3, 5, 5)]
    assert netns.agent_groups(4, 0, 2) == [(None, 1, 2), (None, 3, 4)]
    with pytest.raises(netns.NetnsError):
        netns.Hosts(1)


def test_linkemu_zeroes_udp_checksums_only():
    from lpv_bringup.linkemu import _fix_checksum

    eth = b"\x00" * 12 + b"\x08\x00"
    ip = bytes([0x45, 0, 0, 28, 0, 0, 0, 0, 64, 17, 0, 0]) + b"\x0a\xfb\x01\x0a" * 2
    udp = b"\x1c\xe8\x1c\xe9\x00\x08\xab\xcd"
    out = _fix_checksum(eth + ip + udp)
    assert out[-2:] == b"\x00\x00" and out[:-2] == (eth + ip + udp)[:-2]
    tcp_ip = ip[:9] + b"\x06" + ip[10:]
    assert _fix_checksum(eth + tcp_ip + udp) == eth + tcp_ip + udp


# ----------------------------------------------------------------------------- namespaces
@needs_netns
def test_hosts_created_reachable_and_removed():
    with netns.Hosts(3) as H:
        assert set(_ours()) == {H.ns_bridge, *H.ns}
        for k in range(3):
            r = subprocess.run([*H.exec_prefix(k), "ip", "-o", "addr", "show", "dev", H.dev],
                               capture_output=True, text=True)
            assert f"{H.addr(k)}/24" in r.stdout
            r = subprocess.run([*H.exec_prefix(k), "ip", "-o", "link", "show", "lo"],
                               capture_output=True, text=True)
            assert "UP" in r.stdout
        # a UDP datagram from host 2 to host 0 crosses the bridge; not after a cut
        srv = [sys.executable, "-c",
               "import socket,sys; s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM); "
               f"s.bind(('{H.addr(0)}',7411)); s.settimeout(3); print('ready',flush=True);"
               "\ntry:\n print(s.recv(100).decode())\nexcept OSError:\n print('none')"]
        send = [sys.executable, "-c", "import socket; socket.socket(socket.AF_INET,"
                f"socket.SOCK_DGRAM).sendto(b'hello', ('{H.addr(0)}', 7411))"]
        for cut, want in ((False, "hello"), (True, "none")):
            if cut:
                H.cut(2)
            p = subprocess.Popen([*H.exec_prefix(0), *srv], stdout=subprocess.PIPE, text=True)
            assert p.stdout.readline().strip() == "ready"
            subprocess.run([*H.exec_prefix(2), *send], check=True)
            assert p.communicate(timeout=10)[0].strip() == want
        H.restore(2)
    assert _ours() == []


@needs_netns
def test_stale_namespaces_of_a_killed_run_are_removed():
    dead = subprocess.Popen(["true"])
    dead.wait()
    alive = subprocess.Popen(["sleep", "30"])
    try:
        stale = f"{netns.PREFIX}-{dead.pid}-h0"
        live = f"{netns.PREFIX}-{alive.pid}-h0"
        other = f"lpvx-{dead.pid}-h0"  # not our prefix: left alone
        for ns in (stale, live, other):
            subprocess.run(["ip", "netns", "add", ns], check=True)
        try:
            removed = netns.cleanup_stale()
            names = subprocess.run(["ip", "netns", "list"], capture_output=True,
                                   text=True).stdout
            assert stale in removed and stale not in names
            assert live in names and other in names
        finally:
            for ns in (stale, live, other):
                subprocess.run(["ip", "netns", "del", ns], capture_output=True)
    finally:
        alive.kill()
        alive.wait()


# ----------------------------------------------------------------------------- live runs
def _run(tmp_path, **kw):
    from lpv_bringup.runner import run_network

    run = run_network("paper_example", tmp_path, quiet=True, record=False,
                      agents_per_process=0, start_timeout=60.0, **kw)
    assert _ours() == [], "namespaces left behind"
    return run


@needs_netns
@needs_ros
def test_lockstep_over_three_hosts_equals_the_sampled_reference(tmp_path):
    run = _run(tmp_path, hosts=3, horizon=0.5)
    assert run["status"] == "done", run["reason"]
    assert run["J_live"] == run["J_reference"]  # exactly: same integrator, same inputs
    hosts = run["hosts"]
    assert hosts["count"] == 3 and hosts["discovery_range"] == "SUBNET"
    assert hosts["placement"] == {"gain_server": 0, "plant_sim": 0, "lifecycle_manager": 0,
                                  "agents_1-10": 1,
                                  "agents_11-20": 2}
    assert run["gaps_per_agent"] == {}


@needs_netns
@needs_ros
def test_lockstep_cut_names_the_unreachable_agents_and_stops(tmp_path):
    run = _run(tmp_path, hosts=3, horizon=5.0, timeout=2.0,
               link={"host": 2, "cut_at": 0.3, "cut_for": None})
    # UDP only: with shared memory the cut would not stop anything
    assert run["status"] == "timeout", (run["status"], run["reason"], run["link_cut"])
    # the agents named are the cut host's (those whose control of the step was still on
    # the wire at the cut may be missing from the list): never another host's
    import re

    named = {int(i) for i in re.findall(r"agent_(\d+)", run["reason"])}
    assert named and named <= set(range(11, 21)), run["reason"]
    # it stopped on the cut, short of its 1000 steps (a count, not a stopwatch: a loaded
    # host is slower, the steps are the same)
    assert 0 < run["steps"] < 1000
    assert run["link_cut"]["cut_after_s"] == pytest.approx(0.3, abs=0.2)
    assert named <= {int(i) for i in run["cut_gap_per_agent"]} <= set(range(11, 21))


@needs_netns
@needs_ros
def test_realtime_cut_keeps_stepping_records_the_gap_and_rejoins(tmp_path):
    # T leaves 3.3 s after the restore: rediscovery of the latched writer takes a few
    # participant announcements (0.5 s each), longer when the machine is busy
    cut_at, cut_for, T, h = 0.6, 2.6, 6.5, 0.01
    run = _run(tmp_path, hosts=3, horizon=T, timing="realtime", period=h,
               link={"host": 2, "cut_at": cut_at, "cut_for": cut_for})
    assert run["status"] in ("done", "degraded"), run["reason"]
    assert run["steps"] == round(T / h)  # it kept stepping through the cut
    c = run["link_cut"]
    assert c["cut_after_s"] is not None and c["restored_after_s"] is not None
    c0, c1 = c["cut_step_approx"], c["restore_step_approx"]
    gaps, back = run["cut_gap_per_agent"], run["rejoined_per_agent"]
    assert set(gaps) == {str(i) for i in range(11, 21)}
    for i in gaps:
        first, last = gaps[i]
        assert first <= c0 + 10 and last >= c1 - 10, (i, gaps[i], c0, c1)
        assert back[i] is not None and back[i] > c1, (i, back[i])  # controls again
    # the cut host lost the gain server's latched writer (lease) and found it again
    counts = [n for t, n in c["schedule_writers_after_s"] if t is not None and t > 0]
    assert 0 in counts and 1 in counts[counts.index(0):], c["schedule_writers_after_s"]
    # host 1's agents were never cut off for the whole cut
    assert all(run["gaps_per_agent"].get(str(i), {"longest_steps": 0})["longest_steps"]
               < (c1 - c0) * 0.8 for i in range(1, 11))


@needs_netns
@needs_ros
def test_realtime_delay_on_one_host_makes_its_controls_late(tmp_path):
    run = _run(tmp_path, hosts=3, horizon=1.0, timing="realtime",
               link={"host": 2, "delay_ms": 5.0, "emulator": "auto"})
    # a plant starved of controls may stop early as diverged: that is the link's effect
    assert run["status"] in ("done", "degraded", "diverged") and run["steps"] > 20
    link = run["hosts"]["link"]["2"]
    assert link["delay_ms"] == 5.0 and link["emulator"] in ("netem", "relay")
    # the steps of the start handshake close when answered, late or not (docs/realtime.md)
    late, k = run["missed_per_agent"], run["steps"] - run["start_handshake_steps"]
    slow = sum(late[str(i)] for i in range(11, 21)) / (10 * k)
    # 10 ms added round trip > h = 5 ms: (nearly) every control of host 2 is late
    assert slow > 0.9, (slow, late)


# ----------------------------------------------------------------------------- containers
def _declared(path: Path) -> set[str]:
    """Parameter names a node file declares: declare("x", ...) calls or a PARAMETERS table."""
    import ast

    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(
                node.func, "id", "")) in ("declare", "declare_parameter") and node.args
                and isinstance(node.args[0], ast.Constant)):
            names.add(node.args[0].value)
        elif (isinstance(node, ast.Assign) and any("PARAMETERS" in getattr(t, "id", "")
                                                    for t in node.targets)
              and isinstance(node.value, (ast.Tuple, ast.List))):
            names |= {e.elts[0].value for e in node.value.elts
                      if isinstance(e, ast.Tuple) and isinstance(e.elts[0], ast.Constant)}
            names |= {e.args[0].value for e in node.value.elts  # lpv_ros.params.Param rows
                      if isinstance(e, ast.Call) and e.args
                      and isinstance(e.args[0], ast.Constant)}
    return names


def test_compose_one_service_per_node_with_the_nodes_parameters(tmp_path):
    import yaml

    out = tmp_path / "compose.yaml"
    subprocess.run([sys.executable, str(ROOT / "docker" / "make_compose.py"), "5", "--out",
                    str(out)], check=True)
    for text in (out.read_text(), (ROOT / "docker" / "compose.yaml").read_text()):
        doc = yaml.safe_load(text)
        assert doc["x-node"]["environment"]["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
        assert doc["x-node"]["environment"]["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    doc = yaml.safe_load(out.read_text())
    svc = doc["services"]
    assert set(svc) == {"gain_server", "plant_sim", *(f"agent_{i}" for i in range(1, 6))}
    declared = {
        ("gain_server", "gain_server"): _declared(ROOT / "gain_server" / "gain_server"
                                                  / "gain_server_node.py"),
        ("agent_node", "agent_node"): _declared(ROOT / "agent_node" / "agent_node"
                                                / "follower.py"),
        ("plant_sim", "plant_sim"): _declared(ROOT / "plant_sim" / "plant_sim"
                                              / "plant_sim_node.py"),
    }
    for name, s in svc.items():
        assert s["image"] == "lpv-tracking"
        cmd = s["command"]
        assert cmd[:2] == ["ros2", "run"] and cmd[4] == "--ros-args"
        assert cmd[5:7] == ["-r", f"__node:={name}"]
        params = dict(a.split(":=", 1) for a in cmd[8::2])
        assert cmd[7::2] == ["-p"] * len(params)
        unknown = set(params) - declared[(cmd[2], cmd[3])]
        assert not unknown, (name, unknown)
        if name.startswith("agent_"):
            assert params["agent_id"] == name.split("_")[1]
    assert svc["plant_sim"]["command"][2:4] == ["plant_sim", "plant_sim"]


def test_dockerfile_is_ros_jazzy_and_copies_every_package():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert "FROM ros:jazzy-ros-base" in text
    pkgs = sorted(p.name for p in (ROOT / "ros_ws" / "src").iterdir())
    assert pkgs, "ros_ws/src is empty"
    for pkg in pkgs:
        assert f"COPY {pkg} src/{pkg}" in text, pkg
    # the image's pip pins are the venv's (requirements/*.txt)
    pins = {}
    for req in (ROOT / "requirements").glob("*.txt"):
        for line in req.read_text().splitlines():
            name, sep, version = line.split("#")[0].strip().partition("==")
            if sep:
                pins[name.lower()] = version
    in_image = re.findall(r"([A-Za-z0-9_.-]+)==([0-9][A-Za-z0-9_.]*)", text)
    assert in_image, "no pinned pip package in the Dockerfile"
    for name, version in in_image:
        assert pins.get(name.lower()) == version, (name, version, pins.get(name.lower()))
