"""`lpv run`'s lifecycle manager (lpv_bringup.lifecycle_manager): stages in order, the
transitions through each node's real change_state service, a refusal or a missing node
named in one line, every transition in the report."""

from __future__ import annotations

import json
import random
import time
import uuid

import pytest

rclpy = pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from lpv_bringup.lifecycle_manager import (  # noqa: E402
    _named_twice,
    _Report,
    build_parser,
    main,
    manage,
)
from lpv_core.errors import LPVError  # noqa: E402
from lpv_ros.node_base import ManagedNode  # noqa: E402
from lpv_ros.params import Param  # noqa: E402


class _Managed(ManagedNode):
    PARAMETERS = (Param("refuse", False, "refuse to configure"),)

    def __init__(self, name: str, log: list, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.log = log
        self.autostart()

    def configure(self) -> None:
        if self.params["refuse"]:
            raise OSError("cannot read the schedule")
        self.log.append((self.get_name(), "configure"))

    def on_activate(self, state):
        self.log.append((self.get_name(), "activate"))
        return super().on_activate(state)


@pytest.fixture
def net():
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=random.randint(170, 200))
    executor = SingleThreadedExecutor(context=ctx)
    made = []

    def node(name, **params):
        n = _Managed(name, log, context=ctx, parameter_overrides=[
            Parameter("autostart", value=False),
            *(Parameter(k, value=v) for k, v in params.items())])
        executor.add_node(n)
        made.append(n)
        return n

    log: list = []
    manager = rclpy.create_node(f"m_{uuid.uuid4().hex[:6]}", context=ctx)
    executor.add_node(manager)
    yield node, manager, executor, log
    executor.shutdown()
    for n in (*made, manager):
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def _names() -> tuple[str, str, str]:
    tag = uuid.uuid4().hex[:6]
    return f"server_{tag}", f"agents_{tag}", f"plant_{tag}"


def test_all_configure_then_stages_activate_in_order_the_last_one_last(net, tmp_path) -> None:
    node, manager, executor, log = net
    server, agents, plant = _names()
    nodes = [node(server), node(agents), node(plant)]
    assert log == [] and all(n.transitions == [] for n in nodes)  # autostart:=false waits
    report = _Report(str(tmp_path / "lifecycle.json"))
    manage(manager, executor, [[server], [agents], [plant]], 20.0, report)
    assert sorted(log[:3]) == sorted((n, "configure") for n in (server, agents, plant))
    assert log[3:] == [(server, "activate"), (agents, "activate"), (plant, "activate")]
    written = json.loads((tmp_path / "lifecycle.json").read_text())
    assert [(t["node"], t["transition"], t["result"]) for t in written["transitions"]] == [
        *((n, "configure", "ok") for n in (server, agents, plant)),
        *((n, "activate", "ok") for n in (server, agents, plant))]
    seconds = [t["seconds"] for t in written["transitions"]]
    assert seconds == sorted(seconds)


def test_a_refused_configure_activates_nothing(net, tmp_path) -> None:
    node, manager, executor, log = net
    server, agents, plant = _names()
    node(server, refuse=True)
    node(plant)
    report = _Report(str(tmp_path / "lifecycle.json"))
    with pytest.raises(LPVError, match=f"^{server} refused to configure"):
        manage(manager, executor, [[server], [plant]], 20.0, report)
    assert log == [(plant, "configure")]  # configured, never activated
    assert {(t["node"], t["result"]) for t in report.data["transitions"]} == {
        (server, "failed"), (plant, "ok")}


def test_a_node_not_there_is_named_within_the_timeout(net, tmp_path) -> None:
    node, manager, executor, _log = net
    server, agents, _plant = _names()
    node(server)
    with pytest.raises(LPVError, match=f"no lifecycle service of {agents} within 1 s"):
        manage(manager, executor, [[server, agents]], 1.0, _Report(""))


def test_the_command_line_and_a_failed_run_exit_code(tmp_path, monkeypatch) -> None:
    opts = build_parser().parse_args(["--stage", "a,b", "--stage", "c", "--timeout", "3"])
    assert opts.stage == ["a,b", "c"] and opts.timeout == 3.0
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random.randint(170, 200)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = tmp_path / "lc.json"
    assert main(["--stage", f"absent_{uuid.uuid4().hex[:6]}", "--report", str(out),
                 "--timeout", "0.5"]) == 1
    written = json.loads(out.read_text())
    assert written["status"] == "failed" and "no lifecycle service" in written["reason"]


def test_ros2_lifecycle_verbs_drive_a_node_by_hand(tmp_path) -> None:
    """`ros2 lifecycle nodes|get|set|list` (lpv_ros.lifecycle_cli through the ros2 shim)
    bring up a node started with autostart:=false, in another process."""
    import os
    import shutil
    import subprocess
    import threading

    ros2 = shutil.which("ros2")
    if ros2 is None:
        pytest.skip("no ros2 command (tools/setup_ros.sh installs the shim)")
    domain = random.randint(170, 200)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    log: list = []
    name = f"probe_{uuid.uuid4().hex[:6]}"
    node = _Managed(name, log, context=ctx,
                    parameter_overrides=[Parameter("autostart", value=False)])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    spinning = threading.Thread(target=executor.spin, daemon=True)
    spinning.start()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

    def ros2_lifecycle(*words):
        return subprocess.run([ros2, "lifecycle", *words], env=env, capture_output=True,
                              text=True, timeout=120)

    try:
        assert f"/{name}" in ros2_lifecycle("nodes").stdout.split()
        assert ros2_lifecycle("get", name).stdout.strip() == "unconfigured [1]"
        assert "- configure [1]" in ros2_lifecycle("list", f"/{name}").stdout
        for transition in ("configure", "activate"):
            done = ros2_lifecycle("set", f"/{name}", transition)
            assert (done.returncode, done.stdout.strip()) == (0, "Transitioning successful")
        assert log == [(name, "configure"), (name, "activate")]
        again = ros2_lifecycle("set", f"/{name}", "configure")  # not from 'active'
        assert again.returncode == 1 and "Transitioning failed" in again.stderr
        assert ros2_lifecycle("get", name).stdout.strip() == "active [3]"
        absent = ros2_lifecycle("get", "/absent_node", "--timeout", "0.5")
        assert absent.returncode == 1 and "no service /absent_node/get_state" in absent.stderr
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_foreign_node_of_the_same_name_answering_is_not_a_refusal(net) -> None:
    """Two networks on one domain: both nodes named alike get the request; the first
    answer may be the foreign one's refusal. It is recorded 'ambiguous', and ours is
    brought up all the same (the plant names the foreign network: docs/faults.md)."""
    node, manager, executor, log = net
    name = _names()[0]
    foreign = node(name)
    foreign.trigger_configure()
    foreign.trigger_activate()  # the other network's node, active already
    ours = node(name)
    report = _Report("")
    deadline = time.monotonic() + 20
    while len(_named_twice(manager, [name])) == 0 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    manage(manager, executor, [[name]], 20.0, report)
    assert [t["transition"] for t in ours.transitions] == ["configure", "activate"]
    assert {t["result"] for t in report.data["transitions"]} <= {"ok", "ambiguous"}


def test_a_restarted_process_configures_itself() -> None:
    """lpv run restarts an agent process without its manager: autostart comes back."""
    from lpv_bringup.processes import autostarting

    cmd = ["agent_group", "--ids", "1-3", "--ros-args", "-p", "autostart:=false"]
    assert autostarting(cmd) == [*cmd[:-1], "autostart:=true"]
    assert autostarting(["agent_node", "-p", "agent_id:=2"]) == ["agent_node", "-p",
                                                                 "agent_id:=2"]


def test_the_runs_own_service_name_leaves_a_same_named_foreign_node_alone(net) -> None:
    """lpv run renames its nodes' change_state (deployment.lifecycle_remap) and its manager
    calls that name: a node of the same name from another network gets no request."""
    from lpv_bringup.deployment import lifecycle_remap

    node, manager, executor, log = net
    name, suffix = _names()[0], f"_{uuid.uuid4().hex[:8]}"
    foreign = node(name)
    (old, new), = lifecycle_remap(name, suffix).items()
    ours = _Managed(name, log, context=manager.context, cli_args=[
        "--ros-args", "-r", f"{old}:={new}"], parameter_overrides=[
        Parameter("autostart", value=False)])
    executor.add_node(ours)
    try:
        manage(manager, executor, [[name]], 20.0, _Report(""), suffix=suffix)
        assert [t["transition"] for t in ours.transitions] == ["configure", "activate"]
        assert foreign.transitions == []
    finally:
        executor.remove_node(ours)
        ours.destroy_node()


# ----------------------------------------------------------------------------- lost answers


class _Lossy:
    """A client whose first ``lose`` answers are lost on the way (as Fast DDS drops the
    answer of a server that has not matched the client's response reader yet)."""

    def __init__(self, client, lose: int = 1) -> None:
        from rclpy.task import Future

        self.client, self.lose, self.sent, self._future = client, lose, 0, Future

    def call_async(self, request):
        self.sent += 1
        answered = self.client.call_async(request)  # the node gets it and answers
        return self._future() if self.sent <= self.lose else answered

    def __getattr__(self, name):
        return getattr(self.client, name)


def _until(executor, poll, seconds: float = 20.0):
    end = time.monotonic() + seconds
    while (result := poll()) is None and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    return result


def test_a_state_asked_again_until_an_answer_comes(net) -> None:
    from lpv_ros.lifecycle_call import LifecycleClient

    node, manager, executor, _log = net
    name = _names()[0]
    node(name)
    client = LifecycleClient(manager, f"/{name}")
    client.get = lossy = _Lossy(client.get, lose=2)
    assert _until(executor, lambda: client.ready() or None)
    assert _until(executor, client.state(resend=0.05).poll).current_state.label == "unconfigured"
    assert lossy.sent == 3


def test_a_transition_whose_answer_is_lost_counts_from_the_node_s_state(net) -> None:
    """Sent once (a second configure would be refused), done once the node is asked and
    found in the goal state; a refused one whose answer is lost is not taken as done."""
    from lpv_ros.lifecycle_call import LifecycleClient

    node, manager, executor, log = net
    ok, refusing = _names()[:2]
    node(ok)
    node(refusing, refuse=True)
    clients = {n: LifecycleClient(manager, f"/{n}") for n in (ok, refusing)}
    for c in clients.values():
        c.change = _Lossy(c.change)
        assert _until(executor, lambda c=c: c.ready() or None)
    done = clients[ok].transition(1, resend=0.05)  # configure
    assert _until(executor, done.poll) is True and done.inferred and done.state == "inactive"
    assert not done.pending()  # the state asked is answered: nothing due to go into the void
    assert log == [(ok, "configure")] and clients[ok].change.sent == 1
    refused = clients[refusing].transition(1, resend=0.05)
    assert _until(executor, refused.poll, seconds=0.5) is None
    assert refused.state == "unconfigured" and clients[refusing].change.sent == 1


def test_the_manager_goes_on_past_a_lost_answer(net, monkeypatch) -> None:
    from lifecycle_msgs.srv import ChangeState

    import lpv_ros.lifecycle_call as lifecycle_call

    monkeypatch.setattr(lifecycle_call, "CHANGE_RESEND_SECONDS", 0.2)
    node, manager, executor, log = net
    server, _agents, plant = _names()
    for name in (server, plant):
        node(name)
    create = manager.create_client

    def lossy_client(srv_type, *args, **kwargs):
        client = create(srv_type, *args, **kwargs)
        return _Lossy(client) if srv_type is ChangeState else client

    monkeypatch.setattr(manager, "create_client", lossy_client)
    report = _Report("")
    manage(manager, executor, [[server], [plant]], 20.0, report)
    assert log[2:] == [(server, "activate"), (plant, "activate")]
    assert [t["result"] for t in report.data["transitions"]] == ["ok"] * 4
