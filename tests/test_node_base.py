"""The nodes' skeleton (lpv_ros.params, lpv_ros.node_base): one table declares, checks and
prints every parameter; a managed node refuses bad input in one line and autostarts."""

from __future__ import annotations

import json
import math
import random
import uuid

import pytest
import yaml

rclpy = pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")

from rclpy.parameter import Parameter  # noqa: E402

from lpv_ros.node_base import ManagedNode, Once, write_report  # noqa: E402
from lpv_ros.params import Param, ParameterError, declare, help_text, yaml_text  # noqa: E402

TABLE = (
    Param("timing", "lockstep", "how the plant keeps time", choices=("lockstep", "realtime")),
    Param("timeout", 5.0, "seconds to wait for a control", low=0.0, low_open=True),
    Param("period", 0.0, "step, s (0: the scenario's)", low=1e-4, high=1.0, unset_ok=0.0),
    Param("seed", 0, "uncertainty seed", low=0),
    Param("exit_on_done", False, "exit when done"),
    Param("label", "", "a word"),
    Param("readers", [""], "names"),
)


@pytest.fixture
def context():
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=random.randint(170, 200))
    yield ctx
    rclpy.shutdown(context=ctx)


def _node(context, **overrides):
    from rclpy.node import Node

    return Node(f"t_{uuid.uuid4().hex[:8]}", context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])


def test_check_refuses_out_of_range_and_unknown_words_and_keeps_the_unset_value() -> None:
    timing, timeout, period, seed = TABLE[:4]
    assert "not one of 'lockstep', 'realtime'" in timing.check("fast")
    assert timeout.check(0.0) == "parameter timeout = 0.0 must be in (0, inf]"
    assert timeout.check(math.nan) is not None and timeout.check(1e-9) is None
    assert period.check(0.0) is None and period.check(2.0) is not None
    assert seed.check(-1) is not None and seed.check(0) is None


def test_declare_turns_rclpy_refusals_into_one_line(context) -> None:
    values = declare(_node(context), TABLE)
    assert values == {p.name: p.default for p in TABLE} | {"readers": [""]}
    typed = r"^parameter seed must be of type int, not float \(e\.g\. -p seed:=0\)$"
    with pytest.raises(ParameterError, match=typed):
        declare(_node(context, seed=1.5), TABLE)
    with pytest.raises(ParameterError, match=r"^parameter period = 2\.0 must be in"):
        declare(_node(context, period=2.0), TABLE)
    with pytest.raises(ParameterError, match=r"^parameter seed = -3 must be in \[0, inf\]$"):
        declare(_node(context, seed=-3), TABLE)  # refused by rclpy's range, value named
    unset = (Param("agent_id", 0, "id (0: unset)", low=1, unset_ok=0),)
    with pytest.raises(ParameterError, match=r"\(e\.g\. -p agent_id:=1\)$"):
        declare(_node(context, agent_id="x"), unset)  # the example sets it
    with pytest.raises(ParameterError, match="timing = 'fast' is not one of"):
        declare(_node(context, timing="fast"), TABLE)


def test_the_descriptor_carries_range_and_read_only(context) -> None:
    node = _node(context)
    declare(node, TABLE)
    d = node.describe_parameter("seed")
    assert d.read_only and d.integer_range[0].from_value == 0
    assert node.describe_parameter("timeout").floating_point_range[0].from_value == 0.0
    assert "lockstep" in node.describe_parameter("timing").additional_constraints
    result = node.set_parameters([Parameter("seed", value=3)])[0]
    assert not result.successful  # read-only after start


def test_help_and_yaml_come_from_the_table() -> None:
    text = help_text("ros2 run pkg exe", TABLE, "What it does.")
    for p in TABLE:
        assert f"  {p.name} ({p.kind}" in text
    assert "timeout (float, default 5.0; in (0, inf])" in text
    loaded = yaml.safe_load(yaml_text("pkg", "exe", TABLE, "-p seed:=3"))
    params = loaded["/**"]["ros__parameters"]
    assert params == {p.name: p.default for p in TABLE}
    tricky = (Param("a", "true", "a string that YAML reads as a bool"), Param("b", "1:2", "x"))
    assert yaml.safe_load(yaml_text("p", "e", tricky))["/**"]["ros__parameters"] == {
        "a": "true", "b": "1:2"}


def test_once_logs_each_key_once() -> None:
    lines = []

    class Log:
        def warning(self, text):
            lines.append(text)

    once = Once(Log())
    assert once(("conflict", 3), "agent_3 twice") and not once(("conflict", 3), "again")
    assert once("other", "b") and lines == ["agent_3 twice", "b"] and "other" in once


def test_write_report_is_indented_json(tmp_path) -> None:
    write_report(tmp_path / "r" / "report.json", {"status": "done"})
    assert json.loads((tmp_path / "r" / "report.json").read_text()) == {"status": "done"}
    assert not list((tmp_path / "r").glob(".*tmp"))


class _Probe(ManagedNode):
    PARAMETERS = (Param("file", "", "a file to read"),)

    def __init__(self, **kwargs) -> None:
        super().__init__(f"probe_{uuid.uuid4().hex[:8]}", **kwargs)
        self.configured = 0
        self.autostart()

    def configure(self) -> None:
        if self.params["file"] == "missing":
            raise OSError("cannot read 'missing'")
        self.configured += 1


def test_managed_node_autostarts_or_waits_and_refuses_in_one_line(context) -> None:
    node = _Probe(context=context)
    assert node.configured == 1 and node.error is None
    assert [t["transition"] for t in node.transitions] == ["configure", "activate"]
    idle = _Probe(context=context, parameter_overrides=[Parameter("autostart", value=False)])
    assert idle.configured == 0 and idle.transitions == []
    bad = _Probe(context=context, parameter_overrides=[Parameter("file", value="missing")])
    assert bad.error == "cannot read 'missing'"
    assert bad.transitions[-1] == {**bad.transitions[-1], "transition": "configure",
                                   "result": "failed"}
    typed = _Probe(context=context, parameter_overrides=[Parameter("autostart", value=1)])
    assert typed.params is None and "autostart must be of type bool" in typed.error


def test_a_transition_the_state_has_not_is_refused_not_fatal(context) -> None:
    """rclpy's change_state raises on such an id (and the executor ends the node); a
    managed node answers success=False and goes on (lpv_ros.rclpy_private)."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rclpy.executors import SingleThreadedExecutor

    node = _Probe(context=context)  # active
    client_node = rclpy.create_node(f"c_{uuid.uuid4().hex[:6]}", context=context)
    executor = SingleThreadedExecutor(context=context)
    for n in (node, client_node):
        executor.add_node(n)
    client = client_node.create_client(ChangeState, f"/{node.get_name()}/change_state")
    answers = []
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_DEACTIVATE):
        req = ChangeState.Request()
        req.transition.id = transition
        future = client.call_async(req)
        executor.spin_until_future_complete(future, timeout_sec=20)
        answers.append(future.result().success)
    assert answers == [False, True]  # configure refused in 'active'; the node still serves
    assert node.transitions[-1]["transition"] == "deactivate"
    executor.shutdown()


def test_once_logs_at_several_severities_through_one_rclpy_logger(context) -> None:
    """rclpy refuses one call site logging at two severities: Once has one per level."""
    once = Once(_node(context).get_logger())
    assert once("a", "a warning") and once("b", "an error", "error")
    assert once("c", "a note", "info") and once("d", "another warning")
