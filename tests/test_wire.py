"""The schedule on the wire (lpv_core.wire), without ROS: round trip and validation."""

import math

import numpy as np
import pytest

from lpv_core import wire
from lpv_core.design import synthesize
from lpv_core.errors import LPVError
from lpv_core.gains import schedule_dict
from lpv_core.scenario import load_scenario


@pytest.fixture(scope="module")
def raw():
    return schedule_dict(synthesize(load_scenario("paper_example")))


def test_round_trip_gives_the_exact_gains(raw):
    for mode in ("interpolated", "switching"):
        fields = wire.schedule_to_wire(raw, mode)
        assert fields["scenario_hash"] == raw["scenario_hash"] and fields["mode"] == mode
        assert len(fields["agents"]) == 20
        for a in fields["agents"]:
            src = next(x for x in raw["agents"] if x["id"] == a["id"])
            assert list(a["rho_grid"]) == src[mode]["rho_grid"]
            assert list(a["gains"]) == src[mode]["gains"]
    if raw["performance_bound"] is None:
        assert math.isnan(wire.schedule_to_wire(raw, "interpolated")["performance_bound"])


def _agent(a, fields):
    return wire.agent_from_wire(a["id"], a["neighbors"], a["pinned"], a["rho_grid"],
                                a["gains"], fields["n"], fields["p"], fields["num_followers"])


def test_agent_table_matches_the_schedule(raw):
    fields = wire.schedule_to_wire(raw, "interpolated")
    a = fields["agents"][7]
    nb, pinned, table = _agent(a, fields)
    assert nb == [7] and pinned  # follower 8: chain neighbour 7, observes the leader
    assert np.asarray(table.grid).size * 2 == len(a["gains"])


def test_bad_tables_are_refused(raw):
    fields = wire.schedule_to_wire(raw, "interpolated")
    short = dict(fields["agents"][0], gains=list(fields["agents"][0]["gains"])[:-1])
    with pytest.raises(LPVError, match="gains"):
        _agent(short, fields)
    backwards = dict(fields["agents"][0],
                     rho_grid=list(np.asarray(fields["agents"][0]["rho_grid"])[::-1]))
    with pytest.raises(LPVError):
        _agent(backwards, fields)
