"""Bounded input: every limit refuses before the work that grows with it, in one line.

No stopwatch here (a loaded host is slow, not unbounded): each test shows what cannot grow,
the expensive step is never reached (it raises if called) or the sizes converted stay
within the limit.
"""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
import sys
import types

import numpy as np
import pytest
import yaml

from lpv_core import cli
from lpv_core import scenario as scenario_mod
from lpv_core.errors import LPVError, ScenarioError
from lpv_core.gains import load_schedule
from lpv_core.graphs import analyse_graphs
from lpv_core.limits import DEFAULT_LIMITS, Limits, parse_limits
from lpv_core.scenario import RhoSignal, load_scenario, scenario_from_dict
from lpv_core.validate import _V


def _paper(paper_yaml) -> dict:
    return yaml.safe_load(paper_yaml.read_text())


def _refused(fn, *words, error=ScenarioError):
    """Run fn, which must raise ``error`` with one line containing ``words``."""
    with pytest.raises(error) as ei:
        fn()
    msg = str(ei.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)
    return ei.value


def _never(what: str):
    """A stand-in for an expensive step that the refusal must come before."""
    def called(*args, **kwargs):
        raise AssertionError(f"{what} was reached before the limit refused the input")
    return called


@pytest.fixture
def no_model_work(monkeypatch):
    """The scenario's copy and model building (work that grows with N) must not start."""
    monkeypatch.setattr(scenario_mod, "copy", types.SimpleNamespace(
        deepcopy=_never("copying the scenario")))
    monkeypatch.setattr(scenario_mod, "_model", _never("building the model"))


@pytest.fixture
def converted(monkeypatch):
    """Lengths of every nested list converted to an array (the work that grows)."""
    sizes: list[int] = []
    real = _V._floats

    def floats(self, obj, key, message):
        sizes.append(len(obj) if isinstance(obj, list) else 1)
        return real(self, obj, key, message)

    monkeypatch.setattr(_V, "_floats", floats)
    return sizes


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


def test_million_followers_refused_before_any_work(paper_yaml, no_model_work):
    d = _paper(paper_yaml)
    d["followers"] = 1_000_000  # initial_states still has 21 entries
    e = _refused(lambda: scenario_from_dict(d, "big.yaml"), "followers", "1000000",
                 "max_followers = 2000", "--limit max_followers=N")
    assert e.key == "followers"


def test_raised_follower_limit_is_checked_before_the_initial_states(make_dict, monkeypatch):
    d = make_dict(N=2001)
    with pytest.raises(ScenarioError, match="max_followers"):
        scenario_from_dict(d)
    sc = scenario_from_dict(d, limits=Limits(max_followers=2001))
    assert sc.N == 2001
    d["followers"] = 10 ** 12  # allowed by the limit, yet refused at once by the count check
    monkeypatch.setattr(scenario_mod, "_model", _never("building the model"))
    _refused(lambda: scenario_from_dict(d, limits=Limits(max_followers=10 ** 13)),
             "initial_states", "N+1")


def test_edge_lists_are_bounded(make_dict, paper_yaml, converted):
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
    assert max(converted, default=0) <= DEFAULT_LIMITS.max_dim, max(converted)


def test_matrix_sizes_are_checked_before_conversion(make_dict, converted):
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
    # nothing of the million rows (or the million-long row) reached an array
    assert max(converted, default=0) <= DEFAULT_LIMITS.max_dim, max(converted)


def test_long_runs_and_many_design_points_are_bounded(make_dict):
    d = make_dict(N=2)
    d["simulation"] = {"horizon": 1e9, "period": 1e-3}
    _refused(lambda: scenario_from_dict(d), "simulation", "max_steps")
    d = make_dict(N=2)
    d["design"] = {"count": 10 ** 9}
    _refused(lambda: scenario_from_dict(d), "design.count", "<= 64")


def test_fast_cos_over_a_huge_horizon(make_dict, monkeypatch):
    """rho's range over 10^18 periods: found without sampling them (a handful of points)."""
    d = make_dict(N=2)
    d["rho"] = {"type": "cos", "omega": 1e12, "amplitude": 0.5}
    d["simulation"] = {"horizon": 1e6, "period": 1.0}
    points: list[int] = []
    real = RhoSignal.value

    def value(self, t):
        points.append(int(np.size(t)))
        return real(self, t)

    monkeypatch.setattr(RhoSignal, "value", value)
    sc = scenario_from_dict(d)
    assert sc.rho.range_on(1e6) == (-0.5, 0.5)
    assert max(points, default=0) <= 8, points


# ----------------------------------------------------------------------------- files


def test_file_size_is_checked_before_reading(tmp_path, paper_yaml, monkeypatch):
    big = tmp_path / "big.yaml"
    big.write_text("name: x\ndescription: '" + "a" * (2 << 20) + "'\n")
    # the size comes from stat: the file is never opened
    monkeypatch.setattr(scenario_mod.Path, "open", _never("opening the file"))
    monkeypatch.setattr(scenario_mod.os, "open", _never("opening the file"))
    _refused(lambda: load_scenario(paper_yaml, limits=Limits(max_file_bytes=100)),
             str(paper_yaml), "max_file_bytes = 100")
    _refused(lambda: load_scenario(big), str(big), "scenario", "max_file_bytes")


def test_yaml_alias_bomb_refused(tmp_path, monkeypatch):
    lines = ["name: bomb", 'a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, 10):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    lines.append("description: *a9")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\n")
    # refused while composing: nothing is expanded, nothing reaches the scenario checks
    monkeypatch.setattr(scenario_mod, "scenario_from_dict", _never("checking the scenario"))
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
def test_undecodable_files_are_one_line_naming_the_file(tmp_path, capsys, monkeypatch,
                                                        content, words):
    f = tmp_path / "bad.yaml"
    f.write_bytes(content)
    with monkeypatch.context() as m:
        # refused by the decoder or the parser: the scenario checks are never reached, and
        # text that is not UTF-8 is not even parsed
        m.setattr(scenario_mod, "scenario_from_dict", _never("checking the scenario"))
        if "not UTF-8" in words:
            m.setattr(scenario_mod.yaml, "load", _never("parsing the YAML"))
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


def _lines_run(fn, *args) -> int:
    """How many lines of lpv_core.graphs ``fn(*args)`` executes (a count, not a time)."""
    from lpv_core import graphs

    count = 0

    def trace(frame, event, arg):
        nonlocal count
        if frame.f_code.co_filename != graphs.__file__:
            return None
        if event == "line":
            count += 1
        return trace

    old = sys.gettrace()
    sys.settrace(trace)
    try:
        fn(*args)
    except LPVError:
        pass
    finally:
        sys.settrace(old)
    return count


def test_assumption1_check_is_linear(make_dict):
    """Every follower pinned, a chain of N: one search, not N of them (twice N, twice the
    lines executed; a search per pinned node would be four times)."""
    from lpv_core.graphs import check_assumption1

    N = 2000
    edges = [(k, k + 1) for k in range(1, N)]
    check_assumption1(N, edges, list(range(N, 0, -1)))
    with pytest.raises(LPVError, match="not follower 1 "):
        check_assumption1(N, edges, list(range(N, 1, -1)))

    def work(n: int, first: int) -> int:
        return _lines_run(check_assumption1, n, [(k, k + 1) for k in range(1, n)],
                          list(range(n, first - 1, -1)))

    for first in (1, 2):
        small, large = work(N // 2, first), work(N, first)
        assert large <= 2.2 * small, (first, small, large)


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


def test_schedule_size_checked_before_reading(tmp_path, small_schedule, monkeypatch):
    from lpv_core import gains

    f = tmp_path / "schedule.json"
    f.write_text(json.dumps(small_schedule()))
    monkeypatch.setattr(gains.Path, "open", _never("opening the schedule file"))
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
