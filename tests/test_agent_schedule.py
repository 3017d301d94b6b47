# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Whether an agent takes a gain schedule: ``agent_node.schedule.accept_schedule``, no ROS.

The message is a duck-typed stand-in built from the wire fields a gain server sends
(:func:`lpv_core.wire.schedule_to_wire`).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "agent_node") not in sys.path:
    sys.path.insert(0, str(ROOT / "agent_node"))

from agent_node.schedule import (  # noqa: E402
    AcceptanceParams,
    ShapeChanged,
    accept_schedule,
)
from lpv_core.design import synthesize  # noqa: E402
from lpv_core.errors import LPVError  # noqa: E402
from lpv_core.gains import schedule_dict  # noqa: E402
from lpv_core.integrity import seal_schedule, wire_digest  # noqa: E402
from lpv_core.scenario import load_scenario  # noqa: E402
from lpv_core.wire import schedule_to_wire  # noqa: E402

KEY = b"k" * 32


@pytest.fixture(scope="module")
def raw() -> dict:
    """The paper example's schedule mapping (schedule.json)."""
    return schedule_dict(synthesize(load_scenario("paper_example")))


def message(fields: dict) -> SimpleNamespace:
    """A GainSchedule stand-in with these wire fields."""
    agents = [SimpleNamespace(**a) for a in fields["agents"]]
    return SimpleNamespace(**{**fields, "agents": agents})


def resealed(fields: dict) -> dict:
    """The fields with the digest of their (changed) content."""
    return {**fields, "digest": wire_digest(fields), "signature": ""}


def test_an_agent_takes_its_entry(raw):
    fields = schedule_to_wire(raw, "interpolated")
    got = accept_schedule(message(fields), AcceptanceParams(8, "interpolated"))
    entry = next(a for a in raw["agents"] if a["id"] == 8)
    assert (got.neighbors, got.pinned) == (entry["neighbors"], entry["pinned"])
    assert (got.n, got.p, got.digest, got.mode) == (2, 1, fields["digest"], "interpolated")
    assert got.rho_range == (fields["rho_min"], fields["rho_max"])
    rows = np.asarray(got.table.K_rows(0.3))
    np.testing.assert_array_equal(rows, got.table.K(0.3))


def test_the_same_schedule_again_changes_nothing_and_a_new_one_replaces_it(raw):
    msg = message(schedule_to_wire(raw, "interpolated"))
    params = AcceptanceParams(8)
    current = accept_schedule(msg, params)
    assert accept_schedule(msg, params, current) is None
    older = dataclasses.replace(current, digest="0" * 64)
    assert accept_schedule(msg, params, older).digest == current.digest


def test_a_schedule_that_changes_the_agents_graph_is_refused(raw):
    msg = message(schedule_to_wire(raw, "interpolated"))
    params = AcceptanceParams(8)
    current = dataclasses.replace(accept_schedule(msg, params), digest="0" * 64,
                                  neighbors=[3])
    with pytest.raises(ShapeChanged, match="neighbours, pinning or dimensions"):
        accept_schedule(msg, params, current)


@pytest.mark.parametrize(("params", "text"), [
    (AcceptanceParams(99), "agent_id 99 not in schedule for scenario paper_example "
                           "(followers 1..20)"),
    (AcceptanceParams(8, "switching"), "schedule mode is 'interpolated', this agent is set "
                                       "to mode 'switching'"),
    (AcceptanceParams(8, expected_hash="f" * 64), "expected ffffffffffff"),
    (AcceptanceParams(8, expected_digest="e" * 64), "is not the expected eeeeeeeeeeee"),
    (AcceptanceParams(8, key=KEY), "schedule is not signed, and this agent has a key"),
])
def test_refusals_name_their_reason(raw, params, text):
    msg = message(schedule_to_wire(raw, "interpolated"))
    with pytest.raises(LPVError, match=text.replace("(", r"\(").replace(")", r"\)")):
        accept_schedule(msg, params)


def test_signed_schedules_need_this_agents_key(raw):
    msg = message(schedule_to_wire(seal_schedule(raw, KEY), "interpolated"))
    assert accept_schedule(msg, AcceptanceParams(8, key=KEY)).neighbors == [7]
    with pytest.raises(LPVError, match="signature does not match"):
        accept_schedule(msg, AcceptanceParams(8, key=b"x" * 32))


def test_content_that_does_not_match_its_digest_is_refused(raw):
    fields = schedule_to_wire(raw, "interpolated")
    agents = [dict(a) for a in fields["agents"]]
    agents[7]["gains"] = [g * 2 for g in agents[7]["gains"]]
    with pytest.raises(LPVError, match="does not match its content"):
        accept_schedule(message({**fields, "agents": agents}), AcceptanceParams(8))


def test_an_empty_rho_range_and_a_malformed_entry_are_refused(raw):
    fields = schedule_to_wire(raw, "interpolated")
    with pytest.raises(LPVError, match="empty rho range"):
        accept_schedule(message(resealed({**fields, "rho_min": 2.0})), AcceptanceParams(8))
    agents = [dict(a) for a in fields["agents"]]
    agents[7]["gains"] = agents[7]["gains"][:-1]
    with pytest.raises(LPVError, match="schedule for scenario paper_example: "):
        accept_schedule(message(resealed({**fields, "agents": agents})), AcceptanceParams(8))
