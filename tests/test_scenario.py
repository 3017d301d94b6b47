"""Scenario files: the paper example, the MSD expansion and one-line validation errors."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from lpv_core.errors import LPVError, ScenarioError
from lpv_core.scenario import expand_msd, load_scenario, scenario_from_dict

MASS, KBAR0, KBAR1, K1, K2 = 3.0, 2.4, -1.4, 0.1, 0.1  # Section 4 of the paper
N_PAPER = 20


def _paper_dict(paper_yaml) -> dict:
    return yaml.safe_load(paper_yaml.read_text())


def _assert_one_line(exc: ScenarioError, source: str, key: str, *words: str) -> None:
    """The error is 'SOURCE: KEY: what is wrong' on one line and mentions ``words``."""
    msg = str(exc)
    assert "\n" not in msg
    assert isinstance(exc, LPVError) and isinstance(exc, ValueError)
    assert exc.source == source
    assert exc.key == key
    assert msg.startswith(f"{source}: {key}: "), msg
    for w in words:
        assert w in msg, (w, msg)


# ----------------------------------------------------------------------------- paper example


def test_paper_example_by_name_and_by_path_agree(paper_yaml):
    by_name = load_scenario("paper_example")
    by_path = load_scenario(paper_yaml)
    by_str = load_scenario(str(paper_yaml))
    assert by_name.source == "paper_example"
    assert by_path.source == str(paper_yaml)
    for sc in (by_name, by_path, by_str):
        assert sc.name == "paper_example"
        assert sc.N == N_PAPER
        assert sc.n == 2 and sc.p == 1 and sc.m == 1
        assert sc.gamma == (-1.0, 1.0)
        assert sc.pinned == [1, 8, 12, 15]
        assert sc.comm_edges == [(k, k + 1) for k in range(1, N_PAPER)]
        assert sc.x0.shape == (N_PAPER + 1, 2)
    np.testing.assert_array_equal(by_name.Q, by_path.Q)
    np.testing.assert_array_equal(by_name.x0, by_path.x0)
    assert by_name.content_hash() == by_path.content_hash() == by_str.content_hash()


def test_paper_example_rho_is_cos_t_inside_gamma(paper_scenario):
    sc = paper_scenario
    t = np.linspace(0.0, 12.0, 97)
    np.testing.assert_allclose(sc.rho.value(t), np.cos(t), atol=1e-15)
    np.testing.assert_allclose(sc.rho.derivative(t), -np.sin(t), atol=1e-15)
    assert sc.rho.sup_rate() == pytest.approx(1.0)
    lo, hi = sc.rho.range_on(12.0)
    assert lo == pytest.approx(-1.0) and hi == pytest.approx(1.0)


def test_msd_expansion_matches_the_paper(paper_scenario):
    sc = paper_scenario
    for rho in np.linspace(-1.0, 1.0, 9):
        kbar = KBAR0 + KBAR1 * rho  # 2.4 - 1.4 rho
        expected = np.array([[0.0, 1.0], [-kbar / MASS, 0.0]])
        np.testing.assert_allclose(sc.A(rho), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(sc.B1, [[0.0], [1.0 / MASS]], atol=1e-15)
    np.testing.assert_allclose(sc.B2, [[0.0], [1.0 / MASS]], atol=1e-15)


def test_msd_ring_coupling_edges(paper_scenario):
    sc = paper_scenario
    assert len(sc.coupling) == 42
    pairs = [(k - 1, k) for k in range(1, N_PAPER + 1)] + [(N_PAPER, 0)]  # ring closure
    expected = {(a, b) for a, b in pairs} | {(b, a) for a, b in pairs}
    got = {(e.src, e.dst) for e in sc.coupling}
    assert got == expected
    for e in sc.coupling:
        np.testing.assert_array_equal(e.C, [[K1, K2]])
    # each spring is one group holding exactly the two opposite edges
    groups: dict[str, set] = {}
    for e in sc.coupling:
        groups.setdefault(e.group, set()).add((e.src, e.dst))
    assert len(groups) == 21
    for members in groups.values():
        assert len(members) == 2
        (a, b), (c, d) = sorted(members)
        assert (a, b) == (d, c)


def test_expand_msd_chain_and_explicit_springs():
    model, edges = expand_msd({"mass": 2.0, "kbar": [1.0], "springs": "chain"}, 3)
    assert {(e["from"], e["to"]) for e in edges} == {(0, 1), (1, 0), (1, 2), (2, 1),
                                                     (2, 3), (3, 2)}
    np.testing.assert_allclose(model["A"], [[[0.0, 1.0], [-0.5, 0.0]]])
    _, edges = expand_msd({"mass": 1.0, "kbar": [1.0], "springs": [[1, 3, 0.5, 0.2]]}, 3)
    assert [(e["from"], e["to"], e["C"]) for e in edges] == [(1, 3, [[0.5, 0.2]]),
                                                            (3, 1, [[0.5, 0.2]])]
    assert edges[0]["group"] == edges[1]["group"]


# ----------------------------------------------------------------------------- bad inputs


def test_malformed_yaml_names_file_and_line(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("name: x\nfollowers: [1, 2\ncost: {Q: 1}\n")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(bad)
    _assert_one_line(ei.value, str(bad), ei.value.key, "malformed YAML")
    assert ei.value.key.startswith("line ")


def test_bad_file_in_a_tmp_dir_names_file_and_key(tmp_path, paper_yaml):
    d = _paper_dict(paper_yaml)
    d["cost"]["Q"] = [[10.0, 1.0], [0.0, 100.0]]
    path = tmp_path / "asym.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError) as ei:
        load_scenario(path)
    _assert_one_line(ei.value, str(path), "cost.Q", "symmetric")


def test_missing_key(paper_yaml):
    d = _paper_dict(paper_yaml)
    del d["cost"]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "cost", "missing")


def test_missing_nested_key(paper_yaml):
    d = _paper_dict(paper_yaml)
    del d["cost"]["R"]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "cost.R", "missing")


@pytest.mark.parametrize("where", ["top", "cost", "msd"])
def test_unknown_key(paper_yaml, where):
    d = _paper_dict(paper_yaml)
    target, key = {"top": (d, "colour"), "cost": (d["cost"], "cost.S"),
                   "msd": (d["msd"], "msd.springz")}[where]
    target[key.split(".")[-1]] = 1
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", key, "unknown key")


def test_wrong_B2_rows(make_dict):
    d = make_dict(n=2)
    d["model"]["B2"] = [[0.0], [1.0], [2.0]]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "gen.yaml")
    _assert_one_line(ei.value, "gen.yaml", "model.B2", "shape", "3x1")


def test_wrong_Q_shape(paper_yaml):
    d = _paper_dict(paper_yaml)
    d["cost"]["Q"] = np.eye(3).tolist()
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "cost.Q", "2x2", "3x3")


@pytest.mark.parametrize("Q, word", [
    ([[10.0, 1.0], [0.0, 100.0]], "symmetric"),
    ([[10.0, 0.0], [0.0, -1.0]], "positive definite"),
    ([[1.0, 2.0], [2.0, 1.0]], "positive definite"),   # symmetric, eigenvalues 3 and -1
    ([[1.0, 0.0], [0.0, 0.0]], "positive definite"),   # only semidefinite
])
def test_Q_not_symmetric_positive_definite(paper_yaml, Q, word):
    d = _paper_dict(paper_yaml)
    d["cost"]["Q"] = Q
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "cost.Q", word)


def test_R_not_positive_definite(paper_yaml):
    d = _paper_dict(paper_yaml)
    d["cost"]["R"] = [[-0.001]]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "cost.R", "positive definite")


def test_self_loop_in_communication(paper_yaml):
    d = _paper_dict(paper_yaml)
    d["communication"]["edges"].append([5, 5])
    k = len(d["communication"]["edges"]) - 1
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", f"communication.edges[{k}]", "self-loop", "5")


def test_self_loop_in_coupling(make_dict):
    edge = {"from": 1, "to": 2, "C": [[1.0, 0.0]]}
    loop = {"from": 2, "to": 2, "C": [[1.0, 0.0]]}
    d = make_dict(N=3, coupling=[edge, loop])
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "gen.yaml")
    _assert_one_line(ei.value, "gen.yaml", "coupling.edges[1]", "self-loop", "2")


def test_self_loop_in_msd_springs(paper_yaml):
    d = _paper_dict(paper_yaml)
    d["msd"]["springs"] = [[0, 1], [3, 3]]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "msd.springs[1]", "self-loop")


def test_node_id_out_of_range(paper_yaml, make_dict):
    d = _paper_dict(paper_yaml)
    d["communication"]["edges"][0] = [1, 21]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "communication.edges[0]", "21")

    d = _paper_dict(paper_yaml)
    d["communication"]["pinned"] = [1, 30]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "communication.pinned", "30")

    d = make_dict(N=3, coupling=[{"from": 1, "to": 4, "C": [[1.0, 0.0]]}])
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "gen.yaml")
    _assert_one_line(ei.value, "gen.yaml", "coupling.edges[0].to", "4")


def test_leader_in_communication_edges_rejected(paper_yaml):
    d = _paper_dict(paper_yaml)
    d["communication"]["edges"][0] = [0, 1]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "communication.edges[0]", "leader")


@pytest.mark.parametrize("rho", [
    {"type": "cos", "amplitude": 2.0, "omega": 1.0},
    {"type": "cos", "amplitude": 1.0, "omega": 1.0, "offset": 0.05},
    {"type": "ramp", "start": 0.0, "rate": 0.1},           # reaches 1.2 at t = 12
    {"type": "table", "t": [0.0, 6.0, 12.0], "rho": [0.0, 1.5, 0.0]},
    {"type": "constant", "value": -1.5},
])
def test_rho_leaving_gamma(paper_yaml, rho):
    d = _paper_dict(paper_yaml)
    d["rho"] = rho
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "mine.yaml")
    _assert_one_line(ei.value, "mine.yaml", "rho", "leaves Gamma")


def test_rho_inside_gamma_accepted(paper_yaml):
    d = _paper_dict(paper_yaml)
    d["rho"] = {"type": "cos", "amplitude": 0.5, "omega": 3.0, "offset": 0.5}  # range [0, 1]
    sc = scenario_from_dict(d, "mine.yaml")
    assert sc.rho.range_on(12.0) == pytest.approx((0.0, 1.0))


def test_unknown_builtin_name():
    with pytest.raises(ScenarioError) as ei:
        load_scenario("no_such_scenario")
    _assert_one_line(ei.value, "no_such_scenario", "scenario", "paper_example")


def test_missing_file(tmp_path):
    path = tmp_path / "absent.yaml"
    with pytest.raises(ScenarioError) as ei:
        load_scenario(path)
    _assert_one_line(ei.value, str(path), "scenario", "not found")


# ----------------------------------------------------------------------------- content hash


def test_content_hash_tracks_content_not_source(tmp_path, paper_yaml):
    d = _paper_dict(paper_yaml)
    h = scenario_from_dict(d, "a.yaml").content_hash()
    assert scenario_from_dict(copy.deepcopy(d), "elsewhere/b.yaml").content_hash() == h
    copied = tmp_path / "copy.yaml"
    copied.write_text(paper_yaml.read_text() + "\n# a trailing comment\n")
    assert load_scenario(copied).content_hash() == h

    for mutate in (lambda x: x["cost"]["Q"][0].__setitem__(0, 11.0),
                   lambda x: x["msd"].__setitem__("spring", 0.2),
                   lambda x: x["initial_states"][3].__setitem__(1, 0.05)):
        changed = copy.deepcopy(d)
        mutate(changed)
        assert scenario_from_dict(changed, "a.yaml").content_hash() != h


def test_ragged_second_coefficient_names_its_index(make_dict):
    d = make_dict(n=2)
    d["model"]["A"] = [[[0.0, 1.0], [-1.0, 0.0]], [[0.0, 0.0], [1.0]]]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, "gen.yaml")
    _assert_one_line(ei.value, "gen.yaml", "model.A[1]")
