# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Layers point one way: lpv_core imports no ROS and no bag library, and ``lpv`` grows by plugins.

The bag package (lpv_bag) and the offline analysis (lpv_analysis) stand on lpv_core alone:
no rclpy, nothing of lpv_ros, lpv_recorder, lpv_bringup or the nodes; the analysis builds on
lpv_bag, never the other way round.  The recorder node (lpv_recorder) stands on rclpy,
lpv_core, lpv_ros, lpv_bag and lpv_msgs: the launcher (lpv_bringup) starts it as a process
and may import it, never the other way round, and it needs neither the analysis nor the
other nodes.

Every check that needs a clean interpreter runs in a subprocess: one imports every lpv_core
module and lists what got imported; another hides the ROS side (rclpy, the bag libraries,
lpv_bag, lpv_analysis, lpv_recorder, lpv_bringup, lpv_ros, lpv_msgs) with a
``sys.meta_path`` blocker and runs ``lpv``.

Inside lpv_core the modules form no import cycle, counting the imports written inside
functions (and under ``if TYPE_CHECKING``): the graph is read from the sources with
:mod:`ast`, not from what an interpreter happens to import.

rclpy's private layer (its C extension ``rclpy.impl``, the ``.handle`` of an endpoint or
context, a private name of rclpy, its C logging calls) is used in one module,
:mod:`lpv_ros.rclpy_private`, each use behind a named function with its reason: every
other Python file of the project (packages, scripts, tests, bench, tools) is read, comments and
strings left out, and a use is named by file and line.
"""

from __future__ import annotations

import ast
import io
import os
import re
import subprocess
import sys
import textwrap
import tokenize
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import pytest

from lpv_core import cli

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "lpv_core" / "lpv_core"
#: What lpv_core must never import (the ROS side and the bag libraries).
FORBIDDEN = ("rclpy", "rosbags", "mcap", "mcap_ros2", "lpv_bag", "lpv_analysis", "lpv_recorder",
             "lpv_bringup", "lpv_ros", "lpv_msgs", "ament_index_python")
#: The ROS side: what the ROS-free packages above lpv_core must never import.
ROS_SIDE = ("rclpy", "rcl_interfaces", "rosidl_runtime_py", "lpv_msgs", "lpv_ros", "lpv_recorder",
            "lpv_bringup", "lpv_live", "gain_server", "agent_node", "plant_sim")
#: Package -> what it must not import (wherever the import is written): the bag package
#: and the analysis stand on lpv_core, the analysis on the bag package, not the reverse.
ROS_FREE = {"lpv_bag": (*ROS_SIDE, "lpv_analysis"), "lpv_analysis": ROS_SIDE}
#: The project's own packages (what an import of the project is).
PROJECT = ("lpv_core", "lpv_bag", "lpv_analysis", "lpv_msgs", "lpv_ros", "lpv_recorder",
           "gain_server", "agent_node", "plant_sim", "lpv_bringup", "lpv_live")
#: The project's packages the recorder node stands on (besides rclpy): the launcher above it,
#: the analysis and the other nodes beside it are none of them.
RECORDER_ON = ("lpv_core", "lpv_ros", "lpv_bag", "lpv_msgs")
CORE_VERBS = ("synth", "simulate", "montecarlo", "max-period", "scenarios")
BLOCKER = textwrap.dedent(f"""
    import importlib.abc, sys

    class Hide(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {FORBIDDEN!r}:
                raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
            return None

    sys.meta_path.insert(0, Hide())
    from lpv_core.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def _python(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "lpv_core"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=timeout)


def test_lpv_core_imports_no_ros_and_no_bag_library() -> None:
    """Importing every module of lpv_core pulls in none of :data:`FORBIDDEN`."""
    code = textwrap.dedent(f"""
        import importlib, pkgutil, sys
        import lpv_core
        names = [m.name for m in pkgutil.iter_modules(lpv_core.__path__, "lpv_core.")]
        for name in names:
            importlib.import_module(name)
        bad = sorted(m for m in sys.modules if m.split(".")[0] in {FORBIDDEN!r})
        print(len(names), lpv_core.__file__, bad)
        sys.exit(1 if bad else 0)
    """)
    r = _python("-c", code)
    assert r.returncode == 0, r.stdout + r.stderr
    count, where, _ = r.stdout.split(maxsplit=2)
    assert int(count) >= 14 and str(ROOT / "lpv_core") in where  # the sources, every module


#: An import graph: module -> {imported module of the same package: line of the import}.
Graph = dict[str, dict[str, int]]


def import_graph(package_dir: Path, package: str) -> Graph:
    """Every intra-package import of ``package`` (at ``package_dir``), wherever it is written.

    All ``import`` and ``from ... import`` statements count: at module level, inside
    functions, under ``if TYPE_CHECKING``.  A ``from X import name`` whose ``X.name`` is a
    module of the package is an edge to that module, else to ``X``.
    """
    files = {}
    # a compiled module (.pyx, Cython) is a module of the package too: a leaf here (its
    # imports are C-level or numpy's; it is not Python to parse)
    for path in sorted([*package_dir.rglob("*.py"), *package_dir.rglob("*.pyx")]):
        parts = path.relative_to(package_dir).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        files[".".join((package, *parts))] = path
    graph: Graph = {name: {} for name in files}

    def known(name: str) -> str | None:
        while name and name not in files:  # longest prefix that is a module
            name = name.rpartition(".")[0]
        return name or None

    for name, path in files.items():
        if path.suffix == ".pyx":
            continue
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ".".join(here[: len(here) - node.level + 1])
                    mod = f"{base}.{node.module}" if node.module else base
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in files else mod
                           for a in node.names]
            for target in targets:
                if target == package or target.startswith(package + "."):
                    dst = known(target)
                    if dst and dst != name:
                        graph[name].setdefault(dst, node.lineno)
    return graph


def find_cycle(graph: Graph) -> list[str] | None:
    """One import cycle ``[a, b, ..., a]`` of ``graph``, or None if it is acyclic."""
    state: dict[str, int] = {}  # 1: on the current path, 2: finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


def components(graph: Graph) -> list[set[str]]:
    """The strongly connected components of ``graph`` with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[set[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            comp = {stack.pop()}
            while node not in comp:
                comp.add(stack.pop())
            if len(comp) > 1:
                out.append(comp)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(out, key=min)


def find_cycles(graph: Graph) -> list[list[str]]:
    """One cycle per strongly connected component: every tangle of modules is named."""
    return [find_cycle({a: {b: ln for b, ln in graph[a].items() if b in comp} for a in comp})
            for comp in components(graph)]


def describe_cycle(graph: Graph, cycle: list[str]) -> str:
    """``a -> b -> a`` with the line of every import, for the failure message."""
    steps = ", ".join(f"{a.rpartition('.')[2]}:{graph[a][b]} imports {b.rpartition('.')[2]}"
                      for a, b in zip(cycle, cycle[1:]))
    return f"import cycle {' -> '.join(cycle)} ({steps})"


def test_find_cycle_on_small_graphs() -> None:
    """The cycle finder names a cycle where there is one, and only there."""
    assert find_cycle({"a": {"b": 1}, "b": {"c": 1}, "c": {}, "d": {"a": 1}}) is None
    assert find_cycle({}) is None
    cyc = find_cycle({"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}})
    assert cyc == ["a", "b", "c", "a"]
    g = {"x": {"y": 1}, "y": {"z": 2, "x": 7}, "z": {}}
    assert find_cycle(g) == ["x", "y", "x"]
    assert describe_cycle(g, ["x", "y", "x"]) == ("import cycle x -> y -> x "
                                                  "(x:1 imports y, y:7 imports x)")
    two = {"a": {"b": 1}, "b": {"a": 2, "c": 3}, "c": {"d": 4}, "d": {"c": 5}, "e": {}}
    assert components(two) == [{"a", "b"}, {"c", "d"}]
    assert find_cycles(two) == [["a", "b", "a"], ["c", "d", "c"]]
    assert find_cycles(g | {"z": {}}) == [["x", "y", "x"]] and find_cycles({"a": {}}) == []


def test_import_graph_sees_imports_inside_functions(tmp_path: Path) -> None:
    """Late imports (in a function, under TYPE_CHECKING, ``from . import``) are edges."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import os\nfrom .b import f\n")
    (pkg / "b.py").write_text("def f():\n    from . import c\n    return c\n")
    (pkg / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from pkg.a import thing\n")
    (pkg / "sub" / "d.py").write_text("from ..a import x\nimport pkg.sub\nfrom .. import e\n")
    g = import_graph(pkg, "pkg")
    assert g["pkg.a"] == {"pkg.b": 2} and g["pkg.b"] == {"pkg.c": 2}
    assert g["pkg.c"] == {"pkg.a": 3}
    assert g["pkg.sub.d"] == {"pkg.a": 1, "pkg.sub": 2, "pkg": 3}
    assert find_cycle(g) == ["pkg.a", "pkg.b", "pkg.c", "pkg.a"]


def test_lpv_core_has_no_import_cycle() -> None:
    """No two lpv_core modules need each other, not even through an import in a function."""
    graph = import_graph(CORE, "lpv_core")
    assert len(graph) >= 20 and graph["lpv_core.design"]  # the sources were read
    cycles = find_cycles(graph)
    assert not cycles, "; ".join(describe_cycle(graph, c) for c in cycles)


def test_lpv_without_ros_synthesizes_and_simulates(tmp_path: Path) -> None:
    """With the ROS side hidden, ``lpv`` still helps, synthesizes and simulates (10 s)."""
    r = _python("-c", BLOCKER, "--help")
    assert r.returncode == 0, r.stderr
    for verb in CORE_VERBS:
        assert verb in r.stdout
    hidden = " ".join(r.stdout.split()).partition("not available here: ")[2].split(" (")[0]
    assert {"analyze", "record", "run"} <= set(hidden.split(", ")), r.stdout
    r = _python("-c", BLOCKER, "scenarios")
    assert r.returncode == 0 and "paper_example" in r.stdout, r.stderr
    r = _python("-c", BLOCKER, "synth", "paper_example", "--out", str(tmp_path), "-q")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "schedule.json").is_file() and (tmp_path / "gain_schedule.png").is_file()
    r = _python("-c", BLOCKER, "simulate", "paper_example", "--out", str(tmp_path), "-q")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "simulation.json").is_file() and "J_interpolated" in r.stdout


@pytest.mark.parametrize("verb", ["run", "analyze", "record", "repair"])
def test_plugin_verb_without_ros_is_one_line(verb: str) -> None:
    """A verb whose plugin does not load is one line naming the package and the fix."""
    r = _python("-c", BLOCKER, verb, "paper_example")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"lpv: error: `lpv {verb}`") and cli.PLUGIN_VERBS[verb] in lines[0]
    assert "tools/ros_env.sh" in lines[0]


def _entry_points(monkeypatch, *eps: metadata.EntryPoint) -> None:
    """Make ``lpv`` see exactly these entry points of its verb group."""
    def fake(**kwargs):
        assert kwargs == {"group": cli.VERB_GROUP}
        return list(eps)
    monkeypatch.setattr(metadata, "entry_points", fake)


def test_missing_plugin_names_what_to_install(monkeypatch, capsys) -> None:
    """No plugin package installed: its verbs are one line; the core verbs still parse."""
    _entry_points(monkeypatch)
    for verb, pkg in (("analyze", "lpv_analysis"), ("repair", "lpv_bag"), ("run", "lpv_bringup"),
                      ("record", "lpv_recorder")):
        assert cli.main([verb, "some/bag"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"`lpv {verb}` is not installed" in err[0]
        assert f"package {pkg};" in err[0]
    assert cli.main(["scenarios"]) == 0


def test_plugin_registers_a_verb(monkeypatch, capsys) -> None:
    """An entry point naming ``register(subparsers) -> handler`` adds a verb."""
    import types

    def register(sub):
        s = sub.add_parser("hello", help="say hello")
        s.add_argument("name")
        return lambda args: print(f"hello {args.name}") or 0

    module = types.ModuleType("lpv_test_plugin")
    module.register = register
    monkeypatch.setitem(sys.modules, "lpv_test_plugin", module)
    broken = metadata.EntryPoint("broken", "lpv_no_such_module:register", cli.VERB_GROUP)
    _entry_points(monkeypatch, metadata.EntryPoint("hello", "lpv_test_plugin:register",
                                                   cli.VERB_GROUP), broken)
    assert cli.main(["hello", "world"]) == 0
    assert capsys.readouterr().out.strip() == "hello world"
    assert cli.main(["broken"]) == 2
    err = capsys.readouterr().err
    assert "`lpv broken`" in err and "does not load" in err and "lpv_no_such_module" in err


def test_installed_packages_add_their_verbs() -> None:
    """With the workspace built, ``lpv --help`` lists run, analyze, record and repair."""
    eps = {ep.name: ep.value for ep in metadata.entry_points(group=cli.VERB_GROUP)}
    if "analyze" not in eps:
        pytest.skip("lpv_bringup is not installed (tools/setup_ros.sh, tools/ros_env.sh)")
    assert eps["run"] == "lpv_bringup.verbs:register_run"
    assert eps["record"] == "lpv_recorder.verbs:register_record"  # the recorder's package
    assert eps["analyze"] == "lpv_analysis.verbs:register_analyze"  # the verb with its code
    assert eps["repair"] == "lpv_bag.verbs:register_repair"
    r = _python("-m", "lpv_core.cli", "--help")
    assert r.returncode == 0, r.stderr
    for verb in (*CORE_VERBS, "run", "analyze", "record", "repair"):
        assert f"    {verb}" in r.stdout, verb
    for verb in ("run", "analyze", "record", "repair"):
        r = _python("-m", "lpv_core.cli", verb, "--help")
        assert r.returncode == 0 and f"usage: lpv {verb}" in r.stdout, r.stderr


def imported_roots(package_dir: Path, *scripts: Path) -> dict[str, tuple[str, int]]:
    """Top-level module -> (file, line) of its first import anywhere in ``package_dir``.

    Every ``import`` and absolute ``from ... import`` counts, at module level or inside a
    function; relative imports stay inside the package and are left out.  ``scripts``
    (Python files without the ``.py`` suffix) are read too.
    """
    found: dict[str, tuple[str, int]] = {}
    for path in [*sorted(package_dir.rglob("*.py")), *scripts]:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], (path.name, node.lineno))
    return found


@pytest.mark.parametrize("package", sorted(ROS_FREE))
def test_bag_and_analysis_import_no_ros(package: str) -> None:
    """lpv_bag and lpv_analysis name no rclpy, lpv_ros, lpv_bringup or node package.

    Read from the sources (imports inside functions too), then checked in a clean
    interpreter: importing every module of the package loads none of them.
    """
    roots = imported_roots(ROOT / package / package)
    assert "lpv_core" in roots  # the sources were read
    bad = {name: where for name, where in roots.items() if name in ROS_FREE[package]}
    assert not bad, f"{package} imports " + ", ".join(
        f"{name} ({file}:{line})" for name, (file, line) in sorted(bad.items()))
    code = textwrap.dedent(f"""
        import importlib, pkgutil, sys
        import {package}
        names = [m.name for m in pkgutil.iter_modules({package}.__path__, "{package}.")]
        for name in names:
            importlib.import_module(name)
        bad = sorted(m for m in sys.modules if m.split(".")[0] in {ROS_FREE[package]!r})
        print(len(names), {package}.__file__, bad)
        sys.exit(1 if bad else 0)
    """)
    for lib in ("mcap", "rosbags"):  # the bag libraries of lpv_bag
        pytest.importorskip(lib, reason="the bag libraries are not installed (tools/setup_ros.sh)")
    env = dict(os.environ)
    sources = [str(ROOT / p) for p in ("lpv_core", "lpv_bag", "lpv_analysis")]
    env["PYTHONPATH"] = os.pathsep.join([*sources, env.get("PYTHONPATH", "")])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    count, where, _ = r.stdout.split(maxsplit=2)
    assert int(count) >= 3 and str(ROOT / package) in where  # the sources, every module


def test_the_recorder_stands_on_lpv_ros_and_lpv_bag() -> None:
    """lpv_recorder imports, of the project, only :data:`RECORDER_ON`: no lpv_bringup.

    Read from the sources and its script (imports inside functions too), then checked in a
    clean interpreter: importing every module of lpv_recorder loads no other package of
    the project.
    """
    pkg = ROOT / "lpv_recorder"
    roots = imported_roots(pkg / "lpv_recorder", *sorted((pkg / "scripts").glob("*")))
    assert {"rclpy", "lpv_ros", "lpv_bag"} <= set(roots)  # the sources were read
    others = sorted(set(PROJECT) - set(RECORDER_ON) - {"lpv_recorder"})
    bad = {name: where for name, where in roots.items() if name in others}
    assert not bad, "lpv_recorder imports " + ", ".join(
        f"{name} ({file}:{line})" for name, (file, line) in sorted(bad.items()))
    pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
    code = textwrap.dedent(f"""
        import importlib, pkgutil, sys
        import lpv_recorder
        names = [m.name for m in pkgutil.iter_modules(lpv_recorder.__path__, "lpv_recorder.")]
        for name in names:
            importlib.import_module(name)
        bad = sorted(m for m in sys.modules if m.split(".")[0] in {others!r})
        print(len(names), lpv_recorder.__file__, bad)
        sys.exit(1 if bad else 0)
    """)
    env = dict(os.environ)
    sources = [str(ROOT / p) for p in ("lpv_core", "lpv_bag", "lpv_ros", "lpv_recorder")]
    env["PYTHONPATH"] = os.pathsep.join([*sources, env.get("PYTHONPATH", "")])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    count, where, _ = r.stdout.split(maxsplit=2)
    assert int(count) >= 2 and str(pkg) in where  # the sources, every module


def test_no_lpv_core_module_imports_the_packages_above_it() -> None:
    """lpv_core names neither lpv_bag nor lpv_analysis (nor the ROS side) anywhere."""
    roots = imported_roots(CORE)
    bad = sorted(set(roots) & {"lpv_bag", "lpv_analysis", *ROS_SIDE})
    assert not bad, {name: roots[name] for name in bad}


#: The one module that may use rclpy's private layer.
RCLPY_PRIVATE = ROOT / "lpv_ros" / "lpv_ros" / "rclpy_private.py"
#: How code reaches rclpy's private layer: the C extension (``rclpy.impl``, its
#: ``implementation_singleton``, ``_rclpy``), a private name under rclpy, an endpoint's or
#: context's ``.handle`` (not a call ``.handle(...)``, as logging's), the C calls of rcl's
#: endpoints, wait sets and logging.
PRIVATE_RCLPY = re.compile(
    r"\brclpy\.impl\b|\bimplementation_singleton\b|\b_rclpy|\brclpy(?:\.\w+)*\._\w"
    r"|\.handle\b(?!\s*\()|\.(?:publish_raw|take_message|get_ready_entities)\b"
    r"|\brclpy_logging_\w")
#: Folders not read: builds, caches, logs, the virtual environment, hidden folders
#: (``ros_ws/src`` only links the packages, which are read where they are).
SKIP_DIRS = {"ros_ws", "build", "install", "log", "out", "__pycache__"}
#: What tokenize gives for text that is not code (comments, strings, f-string text); an
#: f-string that is one token (Python < 3.12) is read whole, its expressions are code.
_NOT_CODE = {tokenize.COMMENT, tokenize.STRING, getattr(tokenize, "FSTRING_MIDDLE", -1)}
_F_STRING = re.compile(r"[A-Za-z]*[fF][A-Za-z]*['\"]")


def code_lines(source: str) -> list[str]:
    """The lines of ``source`` with every comment and string blanked out (same columns)."""
    lines = source.splitlines()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in _NOT_CODE or (tok.type == tokenize.STRING
                                         and _F_STRING.match(tok.string)):
            continue
        (r0, c0), (r1, c1) = tok.start, tok.end
        for row in range(r0, r1 + 1):
            line = lines[row - 1]
            a, b = (c0 if row == r0 else 0), (c1 if row == r1 else len(line))
            lines[row - 1] = line[:a] + " " * (b - a) + line[b:]
    return lines


def private_rclpy_uses(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every use of rclpy's private layer in ``source``'s code.

    A line of code matching :data:`PRIVATE_RCLPY`, and any import of a private name from
    rclpy (``from rclpy.x import (..., _name)``, over several lines too).
    """
    found = {}
    text = source.splitlines()
    for row, line in enumerate(code_lines(source), start=1):
        if PRIVATE_RCLPY.search(line):
            found[row] = text[row - 1].strip()
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.ImportFrom) and not node.level and node.module
                and node.module.split(".")[0] == "rclpy"
                and any(a.name.startswith("_") for a in node.names)):
            found.setdefault(node.lineno, text[node.lineno - 1].strip())
    return sorted(found.items())


def _is_python(path: Path) -> bool:
    """A ``.py`` file, or a script without suffix whose first line runs python."""
    if path.suffix == ".py":
        return True
    if path.suffix or not path.is_file():
        return False
    with path.open("rb") as f:
        first = f.readline(200)
    return first.startswith(b"#!") and b"python" in first


def project_sources() -> Iterator[Path]:
    """Every Python file of the project (:func:`_is_python`), outside :data:`SKIP_DIRS`.

    Hidden folders are left out too.
    """
    for folder, dirs, files in os.walk(ROOT):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS and not d.startswith(".")
                         and not d.endswith(".egg-info"))
        for name in sorted(files):
            if _is_python(Path(folder) / name):
                yield Path(folder) / name


def test_private_rclpy_scanner_finds_each_kind_of_use() -> None:
    """The scanner names each kind of use by its line, and no comment, string or look-alike."""
    bad = [
        "from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy",
        "import rclpy.impl.rclpy_implementation",
        "x = 1\nsend = pub.handle.publish_raw",
        "ptr = sub.handle.pointer",
        "ws.add_subscription(s.handle)",
        "ws = WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)",
        "got = take(sub).take_message(cls, True)",
        "ready = ws.get_ready_entities('subscription')",
        "from rclpy import _rclpy_pybind11",
        "from rclpy.logging import (\n    LoggingSeverity, _root_logger,\n)",
        "logger = rclpy.logging._root_logger",
        "impl.rclpy_logging_rcutils_log(severity, name, text, f, file, 0)",
        "print(f'{pub.handle.publish_raw}')",
    ]
    for snippet in bad:
        uses = private_rclpy_uses(snippet)
        assert [row for row, _ in uses] == [2 if snippet.startswith("x = 1") else 1], snippet
    good = [
        "# pub.handle.publish_raw, as a comment says",
        '"""sub.handle.take_message in a docstring."""',
        "x = 'from rclpy.impl import nothing'",
        "logging.getLogger().handle(record)",
        "if p.handled:\n    pass",
        "from rclpy.logging import LoggingSeverity",
        "send = raw_publisher(pub)",
        "import foxglove\nfoxglove._foxglove.enable_logging(10)",
        "lines = ax.get_legend_handles_labels()",
    ]
    for snippet in good:
        assert private_rclpy_uses(snippet) == [], snippet
    assert code_lines('a = """x\ny""" + b  # c\n') == ["a =     ", "     + b     "]


def test_rclpy_private_layer_only_in_lpv_ros_rclpy_private() -> None:
    """Only :mod:`lpv_ros.rclpy_private` uses rclpy's private layer: every other file is read."""
    files = list(project_sources())
    where = {p.relative_to(ROOT).parts[0] for p in files}
    assert {"lpv_ros", "agent_node", "plant_sim", "lpv_live", "lpv_bringup", "tests",
            "bench", "tools"} <= where and RCLPY_PRIVATE in files  # the project was read
    assert len(private_rclpy_uses(RCLPY_PRIVATE.read_text())) >= 6  # it finds the real ones
    bad = [f"{path.relative_to(ROOT)}:{row}: {text}" for path in files if path != RCLPY_PRIVATE
           for row, text in private_rclpy_uses(path.read_text())]
    assert not bad, ("rclpy's private layer outside lpv_ros/lpv_ros/rclpy_private.py "
                     "(add a named function there, with its reason):\n" + "\n".join(bad))


def test_rclpy_private_functions_each_give_one_reason() -> None:
    """Each function of :mod:`lpv_ros.rclpy_private` is in ``__all__`` with a one-line reason."""
    tree = ast.parse(RCLPY_PRIVATE.read_text())
    functions = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    exported = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                    and any(getattr(t, "id", "") == "__all__" for t in n.targets))
    assert len(functions) >= 6
    assert {f.name for f in functions} <= set(exported), "every function is in __all__"
    for f in functions:
        doc = ast.get_docstring(f) or ""
        reasons = [line for line in doc.splitlines() if line.startswith("Reason: ")]
        assert len(reasons) == 1 and len(reasons[0]) > len("Reason: ") + 20, f.name
