"""Scenario files checked before any work: duplicate keys, long lists, paths that are not files.

Each refusal is one line naming the file; the expensive step a refusal must come before is
replaced by one that raises if reached (no stopwatch: a loaded host is slow, not unbounded).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from lpv_core import scenario as scenario_mod
from lpv_core.errors import ScenarioError
from lpv_core.limits import Limits
from lpv_core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _refused(fn, *words):
    """Run fn, which must raise ScenarioError with one line containing ``words``."""
    with pytest.raises(ScenarioError) as ei:
        fn()
    msg = str(ei.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)
    return ei.value


def _never(what: str):
    def called(*args, **kwargs):
        raise AssertionError(f"{what} was reached before the refusal")
    return called


@pytest.fixture(params=["libyaml", "pure"])
def loaders(request, monkeypatch):
    """Run a test with libyaml's parser (when built in) and with PyYAML's pure-Python one."""
    if request.param == "pure":
        monkeypatch.setattr(scenario_mod, "_FAST_LOADER", yaml.SafeLoader)
        monkeypatch.setattr(scenario_mod, "_ScenarioLoader", scenario_mod._NoAliasLoader)
    elif not yaml.__with_libyaml__:
        pytest.skip("PyYAML without libyaml")
    return request.param


@pytest.fixture
def guards(monkeypatch):
    """The event guards load_scenario runs (each one's ``nodes`` is how far it parsed)."""
    seen = []
    real = scenario_mod._EventGuard.check

    def check(self, events):
        seen.append(self)
        return real(self, events)

    monkeypatch.setattr(scenario_mod._EventGuard, "check", check)
    return seen


def _edges_file(path: Path, count: int) -> Path:
    """A scenario whose communication.edges holds ``count`` flow-style pairs (6 bytes each)."""
    path.write_text("name: big\nfollowers: 2\ncommunication:\n  pinned: [1]\n  edges: ["
                    + ",".join(["[1,2]"] * count) + "]\n")
    return path


# ----------------------------------------------------------------------------- duplicate keys


def test_duplicate_top_level_key_names_key_and_both_lines(tmp_path, paper_yaml, loaders):
    f = tmp_path / "dup.yaml"
    f.write_text(paper_yaml.read_text() + "\nfollowers: 5\n")
    first = 1 + next(k for k, line in enumerate(paper_yaml.read_text().splitlines())
                     if line.startswith("followers:"))
    last = len(f.read_text().splitlines())
    e = _refused(lambda: load_scenario(f), str(f), "duplicate key 'followers'",
                 f"lines {first} and {last}")
    assert e.key == f"line {last}"


@pytest.mark.parametrize("text, key, lines", [
    ("name: x\nsimulation:\n  horizon: 1\n  period: 0.1\n  horizon: 2\n", "'horizon'", (3, 5)),
    ("name: x\ncoupling:\n  edges:\n    - {from: 1, to: 2, C: [[1]], from: 3}\n", "'from'",
     (4, 4)),  # reported as "twice on line 4"
    ("name: x\ncoupling:\n  edges:\n    - from: 1\n      to: 2\n    - from: 2\n      to: 1\n"
     "      to: 3\n", "'to'", (7, 8)),
    # the same key spelled two ways is still one key
    ("name: x\nrho:\n  type: constant\n  'type': cos\n", "'type'", (3, 4)),
])
def test_duplicate_nested_key(tmp_path, loaders, text, key, lines):
    f = tmp_path / "dup.yaml"
    f.write_text(text)
    where = f"on lines {lines[0]} and {lines[1]}" if lines[0] != lines[1] else \
        f"twice on line {lines[0]}"
    _refused(lambda: load_scenario(f), str(f), f"line {lines[1]}: duplicate key {key} {where}")


def test_merge_key_may_be_overridden(tmp_path, paper_yaml, loaders):
    """A key after a merge (``<<``) overrides the merged one, as YAML intends: not a duplicate."""
    text = paper_yaml.read_text().replace("\nsimulation:", "\nsimulation:\n  <<: {horizon: 3}", 1)
    assert "<<" in text
    f = tmp_path / "merged.yaml"
    f.write_text(text)
    assert load_scenario(f).simulation.horizon == load_scenario(paper_yaml).simulation.horizon


def test_both_loaders_read_the_same_data(paper_yaml):
    text = paper_yaml.read_text()
    assert yaml.load(text, Loader=scenario_mod._ScenarioLoader) == \
        yaml.load(text, Loader=scenario_mod._NoAliasLoader) == yaml.safe_load(text)


# ----------------------------------------------------------------------------- list lengths


def test_large_edge_list_refused_while_parsing(tmp_path, guards, monkeypatch):
    """130k edges (780 KB, under max_file_bytes): refused at edge 100001, nothing composed."""
    f = _edges_file(tmp_path / "big.yaml", 130_000)
    assert f.stat().st_size < Limits().max_file_bytes
    monkeypatch.setattr(scenario_mod.yaml, "load", _never("composing the YAML"))
    e = _refused(lambda: load_scenario(f), str(f), "communication.edges",
                 "more than 100000 entries exceeds the limit max_edges = 100000",
                 "allow more with --limit max_edges=N")
    assert e.key == "communication.edges"
    (guard,) = guards
    # 3 nodes per edge: the parse stopped at the first edge beyond the limit
    assert 3 * 100_000 <= guard.nodes <= 3 * 100_000 + 20 < 3 * 130_000


@pytest.mark.parametrize("place, body, limits, words", [
    ("coupling.edges", "coupling: {edges: [%s]}", {"max_edges": 4},
     ["a list of more than 4 entries", "max_edges = 4"]),
    ("communication.pinned", "communication: {pinned: [%s]}", {"max_edges": 4},
     ["max_edges = 4"]),
    ("msd.springs", "msd: {springs: [%s]}", {"max_edges": 8},
     ["more than 4 springs (two coupling edges each)", "max_edges = 8"]),
    ("rho.t", "rho: {type: table, t: [%s]}", {"max_table": 4}, ["max_table = 4"]),
    ("model.B1", "model: {B1: [%s]}", {"max_dim": 4},
     ["a matrix of more than 4 rows", "max_dim = 4"]),
    ("coupling.edges[0].C[1]", "coupling: {edges: [{C: [[1], [%s]]}]}", {"max_dim": 4},
     ["a matrix row of more than 4 entries", "max_dim = 4"]),
    # anywhere else: the longest list a scenario may hold
    ("description", "description: [%s]", {"max_edges": 4, "max_table": 3, "max_followers": 2},
     ["a list of more than 4 entries exceeds the limit max_edges = 4", "the most any list"]),
])
def test_each_list_refused_at_its_own_limit(tmp_path, guards, monkeypatch, loaders, place, body,
                                            limits, words):
    f = tmp_path / "long.yaml"
    f.write_text("name: x\n" + body % ", ".join(["1"] * 40) + "\n")
    monkeypatch.setattr(scenario_mod.yaml, "load", _never("composing the YAML"))
    e = _refused(lambda: load_scenario(f, limits=Limits(**limits)), str(f), *words)
    assert e.key == place
    assert guards[0].nodes < 25  # stopped a few entries past the limit, not at entry 40


def test_list_at_its_limit_passes_the_parse(tmp_path, guards, make_dict):
    d = make_dict(N=3)
    d["communication"]["edges"] = [[1, 2], [2, 3], [3, 1]]
    f = tmp_path / "at.yaml"
    f.write_text(yaml.safe_dump(d))
    assert load_scenario(f, limits=Limits(max_edges=3)).comm_edges == [(1, 2), (2, 3), (3, 1)]
    _refused(lambda: load_scenario(f, limits=Limits(max_edges=2)), "communication.edges",
             "max_edges = 2")


def test_deep_nesting_refused_while_parsing(tmp_path, guards, monkeypatch, loaders):
    f = tmp_path / "deep.yaml"
    f.write_text("name: x\ndescription: " + "[" * 40 + "]" * 40 + "\n")
    monkeypatch.setattr(scenario_mod.yaml, "load", _never("composing the YAML"))
    _refused(lambda: load_scenario(f), str(f), "line 2", "malformed YAML", "nested more than 32")


# ----------------------------------------------------------------------------- not files


@pytest.fixture
def never_opened(monkeypatch):
    """os.open refuses (raises instead of blocking) any file that is not a regular file."""
    real = os.open

    def guarded(path, flags, *args, **kwargs):
        if not Path(path).is_file():
            raise AssertionError(f"{path} was opened")
        return real(path, flags, *args, **kwargs)

    monkeypatch.setattr(scenario_mod.os, "open", guarded)


def test_directory(tmp_path, never_opened):
    d = tmp_path / "dir.yaml"
    d.mkdir()
    e = _refused(lambda: load_scenario(d), str(d), "is a directory",
                 "a scenario is a YAML text file")
    assert e.key == "scenario"


def test_directory_by_bare_name(tmp_path, monkeypatch, never_opened):
    """A bare name is a file if one exists, else a built-in scenario."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine").mkdir()
    _refused(lambda: load_scenario("mine"), "mine: scenario: is a directory")
    (tmp_path / "paper_example").mkdir()  # a directory does not hide the built-in
    assert load_scenario("paper_example").name == "paper_example"


def test_fifo_is_refused_and_never_opened(tmp_path, never_opened):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    _refused(lambda: load_scenario(fifo), str(fifo), "not a regular file (a FIFO)",
             "a scenario is a YAML text file")


def test_dev_zero(never_opened):
    if not os.path.exists("/dev/zero"):
        pytest.skip("no /dev/zero")
    _refused(lambda: load_scenario("/dev/zero"), "/dev/zero: scenario: not a regular file "
             "(a character device): a scenario is a YAML text file")


def test_symlink_loop(tmp_path):
    loop = tmp_path / "loop.yaml"
    os.symlink(loop.name, loop)
    _refused(lambda: load_scenario(loop), str(loop), "symlink loop")


def test_path_through_a_file(tmp_path):
    f = tmp_path / "plain"
    f.write_text("x")
    _refused(lambda: load_scenario(f / "s.yaml"), "file not found", "not a directory")


def test_unreadable_file(tmp_path):
    f = tmp_path / "locked.yaml"
    f.write_text("name: x\n")
    f.chmod(0)
    try:
        if os.access(f, os.R_OK):
            pytest.skip("running as root: every file is readable")
        _refused(lambda: load_scenario(f), str(f), "cannot read the file: permission denied")
    finally:
        f.chmod(0o600)


# ----------------------------------------------------------------------------- the CLI


def _make(kind: str, tmp_path: Path) -> Path:
    f = tmp_path / f"{kind}.yaml"
    if kind == "directory":
        f.mkdir()
    elif kind == "fifo":
        os.mkfifo(f)
    elif kind == "loop":
        os.symlink(f.name, f)
    elif kind == "duplicate":
        f.write_text("name: x\nfollowers: 20\nfollowers: 5\n")
    elif kind == "edges":
        _edges_file(f, 20)
    return f


@pytest.mark.parametrize("kind, words", [
    ("directory", "is a directory"),
    ("fifo", "not a regular file (a FIFO)"),
    ("loop", "symlink loop"),
    ("duplicate", "duplicate key 'followers' on lines 2 and 3"),
    ("edges", "exceeds the limit max_edges = 10"),
])
def test_cli_bad_file_is_exit_2_and_one_line(tmp_path, kind, words):
    f = _make(kind, tmp_path)
    # a subprocess with a timeout: a loader that blocked on the FIFO would fail, not hang
    r = subprocess.run([sys.executable, "-m", "lpv_core.cli", "synth", str(f), "--limit",
                        "max_edges=10", "--out", str(tmp_path / "o"), "-q"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"lpv: error: {f}: ") and words in lines[0], lines
    assert not (tmp_path / "o").exists()
