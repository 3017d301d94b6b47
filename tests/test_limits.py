"""Bounded input: every limit refuses before the work that grows with it, in one line."""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
import time

import pytest
import yaml

from lpv_core import cli
from lpv_core.errors import LPVError, ScenarioError
from lpv_core.gains import load_schedule
from lpv_core.graphs import analyse_graphs
from lpv_core.limits import DEFAULT_LIMITS, Limits, parse_limits
from lpv_core.scenario import load_scenario, scenario_from_dict

FAST = 1.0  # seconds: every refusal here is immediate, whatever the size asked for


def _paper(paper_yaml) -> dict:
    return yaml.safe_load(paper_yaml.read_text())


def _refused(fn, *words, error=ScenarioError):
    """Run fn, which must raise ``error`` quickly with one line containing ``words``."""
    t0 = time.perf_counter()
    with pytest.raises(error) as ei:
        fn()
    elapsed = time.perf_counter() - t0
    msg = str(ei.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)
    assert elapsed < FAST, (elapsed, msg)
    return ei.value


# ----------------------------------------------------------------------------- the limits


def test_defaults_and_overrides():
    assert DEFAULT_LIMITS.max_followers == 2000 and DEFAULT_LIMITS.max_file_bytes == 1 << 20
    lim = DEFAULT_LIMITS.with_overrides(["max_followers=5000", "max_dim=128,max_edges=1e6"])
    assert (lim.max_followers, lim.max_dim, lim.max_edges) == (5000, 128, 1_000_000)
    assert parse_limits("max_table=1_000") == {"max_table": 1000}
    for bad, word in (("max_foo=1", "unknown limit"), ("max_dim", "NAME=VALUE"),
                      ("max_dim=0", "positive integer"), ("max_dim=1.5", "positive integer"),
                      ("max_dim=inf", "positive integer")):
        with pytest.raises(LPVError, match=word):
            parse_limits(bad)
    with pytest.raises(LPVError):
        Limits(max_dim=-1)


def test_million_followers_refused_before_any_work(paper_yaml):
    d = _paper(paper_yaml)
    d["followers"] = 1_000_000  # initial_states still has 21 entries
    e = _refused(lambda: scenario_from_dict(d, "big.yaml"), "followers", "1000000",
                 "max_followers = 2000", "--limit max_followers=N")
    assert e.key == "followers"


def test_raised_follower_limit_is_checked_before_the_initial_states(make_dict):
    d = make_dict(N=2001)
    with pytest.raises(ScenarioError, match="max_followers"):
        scenario_from_dict(d)
    sc = scenario_from_dict(d, limits=Limits(max_followers=2001))
    assert sc.N == 2001
    d["followers"] = 10 ** 12  # allowed by the limit, yet refused at once by the count check
    _refused(lambda: scenario_from_dict(d, limits=Limits(max_followers=10 ** 13)),
             "initial_states", "N+1")


def test_edge_lists_are_bounded(make_dict, paper_yaml):
    d = make_dict(N=5)
    _refused(lambda: scenario_from_dict(d, limits=Limits(max_edges=3)),
             "communication.edges", "max_edges = 3")
    d = make_dict(N=5)
    d["coupling"]["edges"] = [{"from": 1, "to": 2, "C": [[1.0, 0.0]]}] * 10 ** 6
    _refused(lambda: scenario_from_dict(d), "coupling.edges", "1000000", "max_edges")
    p = _paper(paper_yaml)
    _refused(lambda: scenario_from_dict(p, limits=Limits(max_edges=39)), "msd.springs",
             "ring", "max_edges = 39")
    p["msd"]["springs"] = [[0, 1]] * 10 ** 6
    _refused(lambda: scenario_from_dict(p), "msd.springs", "max_edges")


def test_matrix_sizes_are_checked_before_conversion(make_dict):
    d = make_dict(N=2)
    row = [0.0] * 10
    d["model"]["B1"] = [row] * 10 ** 6  # a million rows (one shared list: cheap to build)
    _refused(lambda: scenario_from_dict(d), "model.B1", "max_dim = 64")
    d = make_dict(N=2)
    d["cost"]["Q"] = [[1.0] * 10 ** 6, [0.0, 1.0]]
    _refused(lambda: scenario_from_dict(d), "cost.Q", "row", "max_dim")
    d = make_dict(N=2)
    d["model"]["A"] = [[[-1.0, 0.0], [0.0, -1.0]]] * 100
    _refused(lambda: scenario_from_dict(d), "model.A", "max_terms = 16")
    d = make_dict(N=2)
    d["rho"] = {"type": "table", "t": list(range(10 ** 6)), "rho": [0.0] * 10 ** 6}
    _refused(lambda: scenario_from_dict(d), "rho.t", "max_table")


def test_long_runs_and_many_design_points_are_bounded(make_dict):
    d = make_dict(N=2)
    d["simulation"] = {"horizon": 1e9, "period": 1e-3}
    _refused(lambda: scenario_from_dict(d), "simulation", "max_steps")
    d = make_dict(N=2)
    d["design"] = {"count": 10 ** 9}
    _refused(lambda: scenario_from_dict(d), "design.count", "<= 64")


def test_fast_cos_over_a_huge_horizon(make_dict):
    d = make_dict(N=2)
    d["rho"] = {"type": "cos", "omega": 1e12, "amplitude": 0.5}
    d["simulation"] = {"horizon": 1e6, "period": 1.0}
    t0 = time.perf_counter()
    sc = scenario_from_dict(d)
    assert time.perf_counter() - t0 < FAST
    assert sc.rho.range_on(1e6) == (-0.5, 0.5)


# ----------------------------------------------------------------------------- files


def test_file_size_is_checked_before_reading(tmp_path, paper_yaml):
    _refused(lambda: load_scenario(paper_yaml, limits=Limits(max_file_bytes=100)),
             str(paper_yaml), "max_file_bytes = 100")
    big = tmp_path / "big.yaml"
    big.write_text("name: x\ndescription: '" + "a" * (2 << 20) + "'\n")
    _refused(lambda: load_scenario(big), str(big), "scenario", "max_file_bytes")


def test_yaml_alias_bomb_refused(tmp_path):
    lines = ["name: bomb", 'a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, 10):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    lines.append("description: *a9")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\n")
    e = _refused(lambda: load_scenario(bomb), str(bomb), "line 3", "aliases")
    assert e.key == "line 3"


def test_anchor_without_alias_is_fine(paper_yaml, tmp_path):
    text = paper_yaml.read_text().replace("name: paper_example", "name: &n paper_example", 1)
    f = tmp_path / "anchored.yaml"
    f.write_text(text)
    assert load_scenario(f).name == "paper_example"


@pytest.mark.parametrize("content, words", [
    (b"name: x\ndescription: caf\xe9\n", ["not UTF-8", "0xe9", "offset 24"]),
    (bytes(range(256)) * 4, ["not UTF-8"]),
    (b"\x00\x01\x02 binary", ["malformed YAML"]),
    (b"[" * 5000 + b"]" * 5000, ["malformed YAML"]),
    (b"followers: " + b"9" * 5000 + b"\n", ["malformed YAML"]),
])
def test_undecodable_files_are_one_line_naming_the_file(tmp_path, capsys, content, words):
    f = tmp_path / "bad.yaml"
    f.write_bytes(content)
    _refused(lambda: load_scenario(f), str(f), *words)
    assert cli.main(["synth", str(f), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"lpv: error: {f}: "), err


def test_unreadable_file(tmp_path):
    f = tmp_path / "locked.yaml"
    f.write_text("name: x\n")
    f.chmod(0)
    try:
        if f.open("rb"):  # root reads anything: nothing to test then
            pytest.skip("running as root")
    except PermissionError:
        _refused(lambda: load_scenario(f), str(f), "cannot read")
    finally:
        f.chmod(0o600)


def test_cli_limit_option_reaches_the_loader(tmp_path, capsys, paper_yaml):
    assert cli.main(["synth", str(paper_yaml), "--limit", "max_followers=10", "-q",
                     "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "followers: N = 20 exceeds the limit max_followers = 10" in err
    assert cli.main(["synth", "paper_example", "--limit", "max_nothing=1", "-q",
                     "--out", str(tmp_path / "o")]) == 2
    assert "unknown limit 'max_nothing'" in capsys.readouterr().err


# ----------------------------------------------------------------------------- cosmetics


def test_gamma_error_shows_plain_numbers(make_dict):
    d = make_dict(N=2)
    d["gamma"] = [1.0, -1.0]
    e = _refused(lambda: scenario_from_dict(d, "g.yaml"), "got [1, -1]")
    assert "np.float64" not in str(e)


def test_assumption1_error_names_file_and_key(tmp_path, make_dict):
    d = make_dict(N=5, pinned=[5])
    f = tmp_path / "tail.yaml"
    f.write_text(yaml.safe_dump(d))
    sc = load_scenario(f)
    with pytest.raises(LPVError) as ei:
        analyse_graphs(sc)
    assert str(ei.value).startswith(f"{f}: communication: Assumption 1 violated"), ei.value
    assert "follower 1" in str(ei.value)


def test_assumption1_check_is_linear(make_dict):
    """Every follower pinned, a chain of 2000: one search, not N of them."""
    from lpv_core.graphs import check_assumption1

    N = 2000
    edges = [(k, k + 1) for k in range(1, N)]
    t0 = time.perf_counter()
    check_assumption1(N, edges, list(range(N, 0, -1)))
    with pytest.raises(LPVError, match="does not reach follower 1"):
        check_assumption1(N, edges, list(range(N, 1, -1)))
    assert time.perf_counter() - t0 < FAST


# ----------------------------------------------------------------------------- schedules


def test_small_schedule_is_valid(tmp_path, small_schedule):
    f = tmp_path / "schedule.json"
    f.write_text(json.dumps(small_schedule()))
    assert load_schedule(f).N == 3


def _tamper(raw: dict, path: tuple, value) -> dict:
    out = copy.deepcopy(raw)
    obj = out
    for k in path[:-1]:
        obj = obj[k]
    obj[path[-1]] = value
    return out


@pytest.mark.parametrize("path, value, words", [
    (("n",), "2", ["n: expected an integer"]),
    (("n",), 10 ** 6, ["n: 1000000 exceeds the limit max_dim"]),
    (("N",), 10 ** 9, ["max_followers"]),
    (("agents",), {"1": {}}, ["agents: expected a list"]),
    (("agents", 0), "agent", ["agents[0]: expected an object"]),
    (("agents", 0, "id"), 7, ["agents[0].id: 7 must be <= 3"]),
    (("agents", 1, "id"), 1, ["appears twice"]),
    (("agents", 0, "neighbors"), "12", ["neighbors: expected a list of integers"]),
    (("agents", 0, "pinned"), 1, ["pinned: expected true or false"]),
    (("agents", 0, "interpolated", "gains"), ["0.5"] * 6, ["expected a list of numbers"]),
    (("agents", 0, "interpolated", "rho_grid"), [[0.0, 1.0]], ["rho_grid"]),
    (("agents", 0, "switching"), None, ["switching: expected an object"]),
    (("gamma",), "ab", ["gamma: expected a list of numbers"]),
    (("gamma",), [1e400], ["gamma"]),
    (("performance_bound",), "big", ["performance_bound: expected a number"]),
    (("digests",), [], ["does not match its file_digest"]),
    (("agents", 0, "vartheta"), 2.5, ["file_digest"]),  # well-typed: the digest says
])
def test_malformed_schedule_structures_are_one_line(tmp_path, small_schedule, path, value,
                                                    words):
    f = tmp_path / "schedule.json"
    f.write_text(json.dumps(_tamper(small_schedule(), path, value)))
    _refused(lambda: load_schedule(f), str(f), *words, error=LPVError)


@pytest.mark.parametrize("content, words", [
    (bytes(range(256)), ["not UTF-8"]),
    (b"\x00" * 100, ["malformed JSON"]),
    (b"[" * 100000, ["malformed JSON"]),
    (b'{"n": ' + b"9" * 5000 + b"}", ["malformed JSON"]),
    (b"[1, 2]", ["expected an object"]),
])
def test_undecodable_schedule_files(tmp_path, content, words):
    f = tmp_path / "schedule.json"
    f.write_bytes(content)
    _refused(lambda: load_schedule(f), str(f), *words, error=LPVError)


def test_schedule_size_checked_before_reading(tmp_path, small_schedule):
    f = tmp_path / "schedule.json"
    f.write_text(json.dumps(small_schedule()))
    _refused(lambda: load_schedule(f, limits=Limits(max_schedule_bytes=100)), str(f),
             "max_schedule_bytes = 100", error=LPVError)


def _gain_server_built() -> bool:
    if shutil.which("ros2") is None:
        return False
    try:
        from lpv_msgs.msg import AgentState  # noqa: F401 - the generated messages
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _gain_server_built(), reason="the ROS workspace is not built and "
                    "sourced (tools/setup_ros.sh .venv; source tools/ros_env.sh)")
@pytest.mark.parametrize("content", [
    bytes(range(256)) * 8, b'{"n": "2"}', b"[" * 100000, b'{"agents": {"1": 2}}'])
def test_gain_server_executable_logs_one_line_and_exits_1(tmp_path, content):
    f = tmp_path / "schedule.json"
    f.write_bytes(content)
    r = subprocess.run(["ros2", "run", "gain_server", "gain_server", "--ros-args", "-p",
                        f"schedule_file:={f}"], capture_output=True, text=True, timeout=60)
    out = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 1, out
    assert len(out) == 1 and "Traceback" not in out[0], out
    assert "not publishing a gain schedule" in out[0] and str(f) in out[0]
