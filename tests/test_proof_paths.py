# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The proof is checked on every path into the network, against the scenario it carries.

Issue "trustworthy on any host": the hand-run gain server (no ``scenario`` parameter)
published halved, re-sealed gains; a re-sealed ``gamma`` passed the proof; agents took any
schedule whose digest matched.  A schedule now carries its effective scenario
(``effective_scenario``, and the message's ``proof`` field): the gain server, ``lpv run``
and every agent check the gains against it, and every field an agent acts on is covered.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import random
import subprocess
from types import SimpleNamespace

import pytest

from lpv_core.design import synthesize
from lpv_core.errors import LPVError
from lpv_core.families import ring_chain
from lpv_core.gains import schedule_dict
from lpv_core.integrity import seal_schedule, wire_digest
from lpv_core.proof import (
    ProofUnavailable,
    verify_schedule,
    verify_wire_proof,
    wire_proof,
)
from lpv_core.scenario import load_scenario, scenario_from_dict
from lpv_core.wire import schedule_to_wire


@pytest.fixture(scope="module")
def raw() -> dict:
    """The paper example's schedule mapping, as read back from schedule.json."""
    return json.loads(json.dumps(schedule_dict(synthesize(load_scenario("paper_example")))))


def _resealed(raw: dict, edit) -> dict:
    bad = copy.deepcopy(raw)
    edit(bad)
    return json.loads(json.dumps(seal_schedule(bad)))  # digests recomputed: they match


@pytest.mark.parametrize("spec", ["paper_example", "ring_chain", "override"])
def test_the_carried_scenario_loads_back_to_the_same_hash(spec):
    if spec == "ring_chain":
        sc = scenario_from_dict(ring_chain(12), "ring_chain")
    else:
        sc = load_scenario("paper_example")
        if spec == "override":
            sc.override_design(corner_fraction=0.5, objective="theorem2")
    back = scenario_from_dict(json.loads(json.dumps(sc.to_mapping())), "carried")
    assert back.content_hash() == sc.content_hash()
    assert back.effective_config() == json.loads(json.dumps(sc.effective_config()))


def test_a_schedule_proves_itself_with_no_other_file(raw):
    got = verify_schedule(raw, "schedule.json")
    assert got["scenario_hash"] == raw["scenario_hash"] and got["max_eig_pi"] < 0
    # the same with the scenario given, and refused for another scenario's hash
    assert verify_schedule(raw, "s", scenario=load_scenario("paper_example"))["bound"] \
        == pytest.approx(raw["performance_bound"], rel=1e-9)
    other = load_scenario("paper_example")
    other.override_design(corner_fraction=0.5)
    with pytest.raises(LPVError, match="scenario hash"):
        verify_schedule(raw, "s", scenario=other)


def _halve(bad):
    for a in bad["agents"]:
        a["interpolated"]["gains"] = [g / 2 for g in a["interpolated"]["gains"]]


def _gamma(bad):
    bad["gamma"] = [-0.5, 0.5]


def _corner(bad):
    bad["corner_points"][0] += 1e-3


def _bound(bad):
    bad["performance_bound"] *= 0.5


def _table_error(bad):
    bad["table_rel_error"] = 0.0


def _rate(bad):
    bad["rho_dot_max"] = 10.0


def _carried(bad):
    bad["effective_scenario"]["cost"]["Q"][0][0] *= 3.0


def _margin(bad):
    bad["proof"]["margin"] = 1e-30


@pytest.mark.parametrize(("edit", "names"), [
    (_halve, "gains are not what the proof gives"), (_gamma, "Gamma"),
    (_corner, "corner_points"), (_bound, "performance_bound"),
    (_table_error, "table_rel_error"), (_rate, "rho_dot_max"),
    (_carried, "scenario it carries has hash"), (_margin, "margin"),
])
def test_every_field_acted_on_is_covered(raw, edit, names):
    bad = _resealed(raw, edit)
    with pytest.raises(LPVError, match=names) as exc:
        verify_schedule(bad, "schedule.json")
    assert "\n" not in str(exc.value) and not isinstance(exc.value, ProofUnavailable)


@pytest.mark.parametrize("key", ["effective_scenario", "proof"])
def test_a_schedule_without_its_scenario_or_proof_cannot_be_checked(raw, key):
    bad = _resealed(raw, lambda b: b.pop(key))
    with pytest.raises(ProofUnavailable, match="older lpv"):
        verify_schedule(bad, "schedule.json")
    assert schedule_to_wire(bad, "interpolated")["proof"] == ""


@pytest.mark.parametrize("mode", ["interpolated", "switching"])
def test_the_message_carries_a_proof_that_checks_its_fields(raw, mode):
    fields = schedule_to_wire(raw, mode)
    assert fields["proof"] == wire_proof(raw) != ""
    assert verify_wire_proof(fields, fields["proof"])["scenario_hash"] == raw["scenario_hash"]
    # halved gains on the wire, digest recomputed: the proof refuses them
    bad = copy.deepcopy(fields)
    for a in bad["agents"]:
        a["gains"] = [g / 2 for g in a["gains"]]
    with pytest.raises(LPVError, match="gains are not what the proof gives"):
        verify_wire_proof(bad, bad["proof"])
    # a proof of another design does not vouch for these fields
    other = load_scenario("paper_example")
    other.override_design(corner_fraction=0.5)
    foreign = wire_proof(json.loads(json.dumps(schedule_dict(synthesize(other)))))
    with pytest.raises(LPVError, match="hash"):
        verify_wire_proof(fields, foreign)
    with pytest.raises(ProofUnavailable):
        verify_wire_proof(fields, "")
    with pytest.raises(LPVError, match="not valid JSON"):
        verify_wire_proof(fields, "{not json")


agent_schedule = pytest.importorskip("agent_node.schedule",
                                     reason="agent_node is not built (tools/setup.sh)")


def _message(fields: dict) -> SimpleNamespace:
    agents = [SimpleNamespace(**a) for a in fields["agents"]]
    return SimpleNamespace(**{**fields, "agents": agents})


def test_an_agent_acts_only_on_proved_gains(raw):
    accept, params = agent_schedule.accept_schedule, agent_schedule.AcceptanceParams
    fields = schedule_to_wire(raw, "interpolated")
    assert accept(_message(fields), params(3)).proof_checked is True
    # the halved, re-sealed schedule of the README's hand-run network: refused
    halved = schedule_to_wire(_resealed(raw, _halve), "interpolated")
    with pytest.raises(LPVError, match="not what the proof gives"):
        accept(_message(halved), params(3))
    # no proof: refused in one line unless the agent is told to give the check up
    bare = {**fields, "proof": ""}
    with pytest.raises(LPVError, match="allow_unproven_gains") as exc:
        accept(_message(bare), params(3))
    assert "\n" not in str(exc.value)
    assert accept(_message(bare), params(3, allow_unproven=True)).proof_checked is False
    # a proof that is there and fails is refused whatever the agent allows
    with pytest.raises(LPVError, match="not what the proof gives"):
        accept(_message(halved), params(3, allow_unproven=True))


def test_a_schedule_of_another_design_is_never_taken_mid_run(raw):
    accept, params = agent_schedule.accept_schedule, agent_schedule.AcceptanceParams
    current = accept(_message(schedule_to_wire(raw, "interpolated")), params(3))
    other = load_scenario("paper_example")
    other.override_design(corner_fraction=0.5)
    fields = schedule_to_wire(json.loads(json.dumps(schedule_dict(synthesize(other)))),
                              "interpolated")
    with pytest.raises(agent_schedule.ShapeChanged, match="another design"):
        accept(_message(fields), params(3), current)
    # the same design re-made (another digest, same hash) is taken, and the node says so
    older = dataclasses.replace(current, digest="0" * 64)
    assert accept(_message(schedule_to_wire(raw, "interpolated")), params(3), older) \
        is not None
    assert wire_digest(fields) != current.digest


def _gain_server(path, *params: str) -> subprocess.CompletedProcess:
    from lpv_bringup.runner import find_executable

    try:
        exe = str(find_executable("gain_server", "gain_server"))
    except Exception as exc:  # noqa: BLE001 - a skip reason, not a failure
        pytest.skip(f"gain_server not built: {exc}")
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(170, 200)))
    args = [exe, "--ros-args", "-p", f"schedule_file:={path}"]
    for p in params:
        args += ["-p", p]
    return subprocess.run(args, capture_output=True, text=True, timeout=120, env=env)


@pytest.mark.nodes
@pytest.mark.parametrize("edit", ["halved", "gamma"])
def test_the_hand_run_gain_server_checks_the_proof(raw, tmp_path, edit):
    """As the README starts it: no ``scenario`` parameter, the carried scenario decides."""
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(_resealed(raw, _halve if edit == "halved" else _gamma)))
    r = _gain_server(path)
    assert r.returncode == 1
    errors = [ln for ln in (r.stdout + r.stderr).splitlines() if "[ERROR]" in ln]
    assert len(errors) == 1 and str(path) in errors[0], errors
    assert ("not what the proof gives" if edit == "halved" else "Gamma") in errors[0]
    assert "published" not in r.stdout + r.stderr and "Traceback" not in r.stdout + r.stderr


@pytest.mark.nodes
def test_the_gain_server_refuses_an_unprovable_schedule_unless_told(raw, tmp_path):
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(_resealed(raw, lambda b: b.pop("effective_scenario"))))
    r = _gain_server(path)
    errors = [ln for ln in (r.stdout + r.stderr).splitlines() if "[ERROR]" in ln]
    assert r.returncode == 1 and len(errors) == 1 and "allow_unproven_gains" in errors[0]
    # told so explicitly: it publishes, and says the proof was not checked (it then runs
    # until stopped, so it is stopped once it has said so)
    from lpv_bringup.runner import find_executable

    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(170, 200)), PYTHONUNBUFFERED="1")
    p = subprocess.Popen([str(find_executable("gain_server", "gain_server")), "--ros-args",
                          "-p", f"schedule_file:={path}", "-p", "allow_unproven_gains:=true"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    try:
        for line in p.stdout:
            lines.append(line)
            if "published the gain schedule" in line:
                break
    finally:
        p.terminate()
        p.communicate(timeout=30)
    assert any("proof NOT checked" in ln and "published" in ln for ln in lines), lines


def _lpv_run(*args: str) -> subprocess.CompletedProcess:
    import sys
    from pathlib import Path

    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--horizon", "0.1",
           "--no-record", "--domain-id", str(random.randint(110, 160)), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          cwd=Path(__file__).resolve().parents[1])


@pytest.mark.nodes
def test_lpv_run_checks_the_proof_of_a_given_schedule(raw, tmp_path):
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    halved = tmp_path / "halved.json"
    halved.write_text(json.dumps(_resealed(raw, _halve)))
    r = _lpv_run("--out", str(tmp_path / "bad"), "--schedule", str(halved), "-q")
    assert r.returncode == 2 and "not what the proof gives" in r.stderr, r.stderr
    assert not (tmp_path / "bad" / "run.json").exists()
    # an older schedule without its scenario: refused unless told, then run and said
    old = tmp_path / "old.json"
    old.write_text(json.dumps(_resealed(raw, lambda b: (b.pop("effective_scenario"),
                                                         b.pop("proof")))))
    r = _lpv_run("--out", str(tmp_path / "old"), "--schedule", str(old), "-q")
    assert r.returncode == 2 and "--allow-unproven-gains" in r.stderr, r.stderr
    out = tmp_path / "unproven"
    r = _lpv_run("--out", str(out), "--schedule", str(old), "--allow-unproven-gains")
    assert r.returncode == 0, r.stderr[-2000:]
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["proof_checked"] is False
    assert "proof not checked" in (out / "run.md").read_text()
    assert "proof not checked" in r.stdout.strip().splitlines()[-1]


@pytest.mark.nodes
def test_lpv_run_uses_a_given_schedule_and_reuses_it_unsolved(raw, tmp_path):
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    given = tmp_path / "given.json"
    given.write_text(json.dumps(raw))
    out = tmp_path / "run"
    r = _lpv_run("--out", str(out), "--schedule", str(given))
    assert r.returncode == 0, r.stderr[-2000:]
    said = r.stdout + r.stderr
    assert "using --schedule" in said and "synthesizing" not in said, said
    run = json.loads((out / "run.json").read_text())
    assert run["proof_checked"] is True and run["J_live"] == run["J_reference"]
    assert json.loads((out / "schedule.json").read_text())["file_digest"] == raw["file_digest"]
    r = _lpv_run("--out", str(out))  # OUT/schedule.json of this design: reused, proved
    said = r.stdout + r.stderr
    assert r.returncode == 0 and "reusing" in said and "synthesizing" not in said, said
