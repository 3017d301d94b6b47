# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The README's `ros2 run` lines run the paper's network as written; the params files fit.

Issue: the README's `ros2 run` lines did not add up to a working network.  The test takes
the code block under "By hand with `ros2 run`" from README.md, runs its lines in a fresh
folder on a private domain (the last one, the plant, in the foreground as a user would
wait for it; the others in the background, the recorder first, up before the next line)
and checks that the plant ran the horizon and exited on its own, and that the recorder
started first has every step in its bag (issue 33).  The README's compare sequence (two
`lpv run` lines, then `lpv analyze` of both bags) runs as written with a short horizon.
Each package's parameter file (``share/<pkg>/config/*.yaml``) must list every parameter
its node declares, with a value of the declared type.
"""

from __future__ import annotations

import json
import os
import random
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")


from lpv_bringup.processes import find_executable  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: Bounds a loaded host meets: the network up and 2400 lockstep steps [s].
PLANT_WITHIN = 600.0
STOP_WITHIN = 10.0


#: Bound of a wait for a recorder to come up (only reached if it hangs) [s].
RECORDER_WITHIN = 120.0


def _readme_lines(marker: str = "**By hand with `ros2 run`**") -> list[str]:
    """The lines of the README's first code block after ``marker``."""
    text = (ROOT / "README.md").read_text()
    start = text.index(marker)
    begin = text.index("```", start) + 3
    block = text[begin:text.index("```", begin)]
    return [ln.strip() for ln in block.splitlines() if ln.strip()]


def _argv(line: str) -> list[str]:
    argv = shlex.split(line, comments=True)
    if argv[0] == "lpv":
        return [sys.executable, "-m", "lpv_core.cli", *argv[1:]]
    if argv[0] == "ros2":
        ros2 = shutil.which("ros2")
        if ros2 is None:
            pytest.skip("no ros2 command (tools/setup.sh installs the shim)")
        return [ros2, *argv[1:]]
    raise AssertionError(f"README line of an unknown command: {line}")


# Known defect (issue 29, open): on this host kind the hand-run network's bag sometimes
# starts late (a recorder started first misses the first hundreds of steps) or lacks
# controls the plant counted in time; seen in about half of the runs on 2026-12-24 with and
# without the N = 1000 start-up changes. Marked non-strict so that it still runs and
# reports, until the recorder's join is fixed.
def test_the_readme_ros2_run_lines_run_the_network(tmp_path):
    lines = _readme_lines()
    assert lines[0].startswith("lpv synth") and "exit_on_done:=true" in lines[-1], lines
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(120, 160)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    r = subprocess.run(_argv(lines[0]), cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    background = []
    try:
        for k, line in enumerate(lines[1:-1]):
            log = open(tmp_path / f"node_{k}.log", "w")  # noqa: SIM115 - closed below
            background.append((subprocess.Popen(_argv(line), cwd=tmp_path, env=env,
                                                stdout=log, stderr=subprocess.STDOUT), log))
            if line.startswith("lpv record"):  # started first: up before the network
                _wait_for_text(tmp_path / f"node_{k}.log", "recording ", background[-1][0])
        plant = subprocess.run(_argv(lines[-1]), cwd=tmp_path, env=env, capture_output=True,
                               text=True, timeout=PLANT_WITHIN)
    finally:
        for p, _log in background:
            p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_WITHIN
        for p, log in background:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            log.close()
    logs = "".join((tmp_path / f"node_{k}.log").read_text() for k in range(len(background)))
    assert plant.returncode == 0, plant.stdout[-3000:] + plant.stderr[-3000:]
    result = json.loads((tmp_path / "out" / "plant.json").read_text())
    assert result["status"] == "done" and result["steps"] > 0, result
    assert "Traceback" not in logs + plant.stdout + plant.stderr, logs[-3000:]
    # the recorder started first has every step (no expected_readers on the plant's line)
    bag = [ln for ln in lines if ln.startswith("lpv record")]
    assert bag and "expected_readers" not in lines[-1], lines
    out = shlex.split(bag[0], comments=True)[2]
    r = subprocess.run(_argv(f"lpv analyze {out} --out out/analysis --no-figures -q"),
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    ana = json.loads((tmp_path / "out" / "analysis" / "analysis.json").read_text())
    ana = {**next(iter(ana["runs"].values())), **ana}  # the one run's reconstruction too
    # every step from step 0 is in the bag; the README's plant runs in real time, where a
    # control that came late (the plant counts it) leaves its step held, nothing else may
    assert ana["first_step"] == 0 and not ana["missing_steps"], ana
    assert ana["steps"] == result["steps"] and ana["proof_checked"], ana
    assert ana["held_steps"] <= result["late_controls"], (ana, result)
    assert ana["complete"] == (ana["held_steps"] == 0), ana
    assert ("INCOMPLETE" in r.stdout) == (not ana["complete"]), r.stdout
    assert "recorder in the graph" in plant.stdout + plant.stderr  # the gate waited for it


def _wait_for_text(log: Path, text: str, proc: subprocess.Popen) -> None:
    """Until ``text`` is in ``log`` (the process up); fail if it exits or hangs."""
    deadline = time.monotonic() + RECORDER_WITHIN
    while text not in log.read_text():
        assert proc.poll() is None, log.read_text()[-3000:]
        assert time.monotonic() < deadline, f"no {text!r} in {log}: " + log.read_text()[-3000:]
        time.sleep(0.1)


def test_the_readme_compare_lines_make_the_bags_they_compare(tmp_path):
    """`lpv synth` of "Using it", the two `lpv run` lines and the compare line, as written
    (the runs with a short horizon): both bags exist and are compared."""
    using = [ln.split()[1:] for ln in _readme_lines("## Using it")]
    synth = next(" ".join(["lpv", *a]) for a in using if a[:1] == ["synth"])
    capture = _readme_lines("**Capturing runs.**")
    compare = next(ln for ln in capture if ln.startswith("lpv analyze out/interp/bag"))
    runs = capture[capture.index(compare) - 2:capture.index(compare)]
    assert [r.split()[:2] for r in runs] == [["lpv", "run"]] * 2, capture
    assert "--gains switching" in runs[1] and "--gains" not in runs[0], runs
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("ROS_DOMAIN_ID", None)  # each run picks a private domain
    for line in [synth, *(f"{r} --horizon 0.5" for r in runs), compare]:
        r = subprocess.run(_argv(line), cwd=tmp_path, env=env, capture_output=True,
                           text=True, timeout=PLANT_WITHIN)
        assert r.returncode == 0, (line, r.stdout[-3000:], r.stderr[-3000:])
    ana = json.loads((tmp_path / "out" / "compare" / "analysis.json").read_text())
    assert ana["complete"] and "J_switching" in ana, ana
    assert ana["runs"]["interpolated"]["mode"] == "interpolated"
    assert ana["runs"]["switching"]["mode"] == "switching"
    assert (tmp_path / "out" / "compare" / "comparison.png").is_file()


def test_the_readme_scenario_lines_run_as_written(tmp_path):
    """The built-in scenarios and families of "Using it" (cheap: seconds each), as written.

    ``lpv scenarios`` lists them; ``small_ring`` is guaranteed; ``ring_chain:50`` is not by
    default and says so, with ``--try-harder`` among what may give one, as the README
    says.
    """
    using = _readme_lines("## Using it")
    cheap = [ln for ln in using if " scenarios" in ln.split("#")[0]
             or any(w in ln for w in ("synth small_ring", "synth ring_chain:"))]
    assert len(cheap) == 3, using
    readme = (ROOT / "README.md").read_text()
    assert "`ring_chain:50` has no Theorem 2 guarantee by default" in readme
    printed = {}
    for line in cheap:
        argv = shlex.split(line, comments=True)
        assert argv[0] == ".venv/bin/lpv", line
        r = subprocess.run([sys.executable, "-m", "lpv_core.cli", *argv[1:]], cwd=tmp_path,
                           capture_output=True, text=True, timeout=PLANT_WITHIN)
        assert r.returncode == 0, (line, r.stderr[-3000:])
        printed[argv[1] if argv[1] == "scenarios" else argv[2]] = r.stdout
    assert "small_ring:" in printed["scenarios"] and "ring_chain:N:" in printed["scenarios"]
    assert "[guaranteed]" in printed["small_ring"].splitlines()[0]
    first = printed["ring_chain:50"].splitlines()[0]
    assert "no Theorem 2 guarantee" in first and "--try-harder" in first, first
    for out in ("out/small", "out/rc50"):
        assert (tmp_path / out / "schedule.json").is_file()
        assert (tmp_path / out / "rho_delta.png").is_file()


def test_the_readme_links_and_named_files_exist():
    """Every relative link of the README, and every docs/ file it names, is in the tree."""
    import re

    text = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\(([^)#:]+)\)", text)
    named = re.findall(r"\b(docs/[\w./-]+\.(?:md|json))", text)
    assert "docs/foxglove-layout.json" in named and "docs/live-view.md" in links
    for rel in set(links) | set(named):
        assert (ROOT / rel).exists(), rel


#: (package, executable, node module): the installed file is
#: ``share/<package>/config/<executable>.yaml``, the table the module's ``PARAMETERS``.
NODES = [("plant_sim", "plant_sim", "plant_sim.plant_sim_node"),
         ("gain_server", "gain_server", "gain_server.gain_server_node"),
         ("agent_node", "agent_node", "agent_node.agent_node"),
         ("lpv_recorder", "record", "lpv_recorder.recorder"),
         ("lpv_live", "live_view", "lpv_live.live_view_node")]


def _table(module: str) -> tuple:
    """The node module's parameter table (``_PARAMETERS`` in a module not converted yet)."""
    import importlib

    mod = importlib.import_module(module)
    return tuple(getattr(mod, "PARAMETERS", None) or mod._PARAMETERS)


def _defaults(table) -> dict:
    """``{name: default}`` of Param rows or (name, default, text) tuples (None: unset)."""
    return {getattr(r, "name", None) or r[0]:
            r.default if hasattr(r, "default") else r[1] for r in table}


def _installed(pkg: str, exe: str) -> Path:
    try:
        prefix = find_executable(pkg, exe).parents[2]
    except Exception as exc:  # noqa: BLE001 - a skip reason
        pytest.skip(f"not built: {exc}")
    return prefix / "share" / pkg / "config" / f"{exe}.yaml"


@pytest.mark.parametrize("pkg, exe, module", NODES)
def test_each_params_file_holds_every_parameter_with_its_default(pkg, exe, module):
    """The installed file is the node's declared defaults, every one (issue 33: a file of
    other values made a hand run write plant.json where it was started), and it is the text
    its table gives (``lpv_ros.params.yaml_text``: issue 32, one table for declare, --help
    and the file)."""
    import importlib

    from lpv_ros.params import Param, module_yaml

    table = _table(module)
    path = _installed(pkg, exe)
    source = ROOT / pkg / "config" / f"{exe}.yaml"
    assert path.is_file(), path
    assert path.read_bytes() == source.read_bytes()
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    # a tuple table's unset string array (default None) cannot be written in YAML: left out
    defaults = {n: d for n, d in _defaults(table).items() if d is not None}
    assert sorted(values) == sorted(defaults), (pkg, values)
    for pname, default in defaults.items():
        want = list if isinstance(default, list) else type(default)
        assert isinstance(values[pname], want), (pkg, pname, values[pname])
        assert values[pname] == default, (pkg, pname, values[pname], default)
    if not all(isinstance(r, Param) for r in table):
        pytest.skip(f"{module}'s table is not lpv_ros.params.Param rows yet")
    assert source.read_text() == module_yaml(pkg, exe, importlib.import_module(module)), (
        f"{source} is not its table's text: regenerate it with `python -m lpv_ros.params "
        f"{pkg} {exe} {module} > {pkg}/config/{exe}.yaml`")


def test_the_gain_server_runs_from_its_params_file(tmp_path, gain_server_output):
    """`--ros-args --params-file share/gain_server/config/gain_server.yaml -p
    schedule_file:=...`, as documented: rclpy reads it, the schedule's proof is checked
    against the scenario it carries, it publishes."""
    from lpv_core.cli import main as lpv_main

    assert lpv_main(["synth", "paper_example", "--out", str(tmp_path / "out" / "paper"),
                     "-q"]) == 0
    path = _installed("gain_server", "gain_server")
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(120, 160)),
               PYTHONUNBUFFERED="1")
    out = gain_server_output([str(find_executable("gain_server", "gain_server")),
                              "--ros-args", "--params-file", str(path), "-p",
                              "schedule_file:=out/paper/schedule.json"], env, cwd=tmp_path,
                             stop_within=STOP_WITHIN)
    assert "gains proved against scenario 'paper_example'" in out, out
    assert "published the gain schedule" in out, out


def test_the_launch_plan_follows_the_scenario_and_declared_parameters(tmp_path):
    """The launch file's nodes (lpv_bringup.network_plan, launch is not on PyPI): N from
    the schedule or the scenario, the node names lpv run gives its network, and only
    parameters the nodes declare."""
    import yaml as _yaml

    from lpv_bringup.network_plan import network_nodes
    from lpv_core.cli import main as lpv_main
    from lpv_core.families import ring_chain

    scenario = tmp_path / "ring_chain_7.yaml"
    scenario.write_text(_yaml.safe_dump(ring_chain(7)))
    assert lpv_main(["synth", str(scenario), "--out", str(tmp_path / "s"), "-q"]) == 0
    tables = {pkg: set(_defaults(_table(m))) for pkg, _e, m in NODES}
    for plan in (network_nodes(str(scenario)),
                 network_nodes(str(scenario), str(tmp_path / "s" / "schedule.json"))):
        names = [n.name for n in plan]
        assert names == ["gain_server", "plant_sim", *(f"agent_{i}" for i in range(1, 8))]
        for n in plan:
            assert set(n.parameters) <= tables[n.package], (n.name, n.parameters)
    assert len(network_nodes("paper_example")) == 2 + 20
