# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Layers point one way: lpv_core imports no ROS and no bag library, and ``lpv`` grows by plugins.

Every check that needs a clean interpreter runs in a subprocess: one imports every lpv_core
module and lists what got imported; another hides the ROS side (rclpy, the bag libraries,
lpv_bringup, lpv_ros, lpv_msgs) with a ``sys.meta_path`` blocker and runs ``lpv``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import pytest

from lpv_core import cli

ROOT = Path(__file__).resolve().parents[1]
#: What lpv_core must never import (the ROS side and the bag libraries).
FORBIDDEN = ("rclpy", "rosbags", "mcap", "mcap_ros2", "lpv_bringup", "lpv_ros", "lpv_msgs",
             "ament_index_python")
CORE_VERBS = ("synth", "simulate", "montecarlo", "sampling", "scenarios")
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


def test_lpv_without_ros_synthesizes_and_simulates(tmp_path: Path) -> None:
    """With the ROS side hidden, ``lpv`` still helps, synthesizes and simulates (10 s)."""
    r = _python("-c", BLOCKER, "--help")
    assert r.returncode == 0, r.stderr
    for verb in CORE_VERBS:
        assert verb in r.stdout
    assert "not available here: analyze, record, run" in " ".join(r.stdout.split())
    r = _python("-c", BLOCKER, "scenarios")
    assert r.returncode == 0 and "paper_example" in r.stdout, r.stderr
    r = _python("-c", BLOCKER, "synth", "paper_example", "--out", str(tmp_path), "-q")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "schedule.json").is_file() and (tmp_path / "gain_schedule.png").is_file()
    r = _python("-c", BLOCKER, "simulate", "paper_example", "--out", str(tmp_path), "-q")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "simulation.json").is_file() and "J_interpolated" in r.stdout


@pytest.mark.parametrize("verb", ["run", "analyze", "record"])
def test_plugin_verb_without_ros_is_one_line(verb: str) -> None:
    """A verb whose plugin does not load is one line naming the package and the fix."""
    r = _python("-c", BLOCKER, verb, "paper_example")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"lpv: error: `lpv {verb}`") and "lpv_bringup" in lines[0]
    assert "tools/ros_env.sh" in lines[0]


def _entry_points(monkeypatch, *eps: metadata.EntryPoint) -> None:
    """Make ``lpv`` see exactly these entry points of its verb group."""
    def fake(**kwargs):
        assert kwargs == {"group": cli.VERB_GROUP}
        return list(eps)
    monkeypatch.setattr(metadata, "entry_points", fake)


def test_missing_plugin_names_what_to_install(monkeypatch, capsys) -> None:
    """No lpv_bringup installed: its verbs are one line; the core verbs still parse."""
    _entry_points(monkeypatch)
    assert cli.main(["analyze", "some/bag"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "`lpv analyze` is not installed" in err[0]
    assert "lpv_bringup" in err[0]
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


def test_installed_lpv_bringup_adds_its_verbs() -> None:
    """With the workspace built, ``lpv --help`` lists run, analyze and record."""
    eps = {ep.name: ep.value for ep in metadata.entry_points(group=cli.VERB_GROUP)}
    if "analyze" not in eps:
        pytest.skip("lpv_bringup is not installed (tools/setup_ros.sh, tools/ros_env.sh)")
    assert eps["run"] == "lpv_bringup.verbs:register_run"
    r = _python("-m", "lpv_core.cli", "--help")
    assert r.returncode == 0, r.stderr
    for verb in (*CORE_VERBS, "run", "analyze", "record"):
        assert f"    {verb}" in r.stdout, verb
    for verb in ("run", "analyze", "record"):
        r = _python("-m", "lpv_core.cli", verb, "--help")
        assert r.returncode == 0 and f"usage: lpv {verb}" in r.stdout, r.stderr
