"""The `lpv` CLI: contract keys of report.json / schedule.json / simulation.json, bad input."""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lpv_core.cli import main
from lpv_core.gains import load_schedule
from lpv_core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
REPORT_KEYS = {"N", "sigma", "lambda_hat", "theta", "design_points", "beta", "corners", "lmi",
               "eta", "varrho", "varrho_paper_formula", "q", "q_paper_formula", "rho_dot_max",
               "bound", "bound_paper_formula", "solve_seconds"}
LMI_KEYS = {"rho", "status", "max_eig_pi", "bound_thm1"}


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    assert main(["synth", "paper_example", "--out", str(out), "-q"]) == 0
    return out


def test_report_contract(synth_dir):
    rep = json.loads((synth_dir / "report.json").read_text())
    assert REPORT_KEYS <= set(rep)
    assert rep["N"] == 20 and len(rep["theta"]) == 20
    assert len(rep["beta"]) == len(rep["design_points"]) == len(rep["lmi"])
    assert all(len(c) == 2 and c[0] < c[1] for c in rep["corners"])
    for p in rep["lmi"]:
        assert LMI_KEYS <= set(p)
        assert p["status"] == "optimal" and p["max_eig_pi"] < 0
    # the corrected varrho includes |d gamma / d rho| > 1 (errata 5)
    assert rep["varrho"] > rep["varrho_paper_formula"]
    assert rep["q"] < 1 and rep["bound"] > 0 and rep["solve_seconds"] > 0
    assert (synth_dir / "report.md").read_text().startswith("# Synthesis report")


def test_schedule_file_round_trip(synth_dir):
    sched = load_schedule(synth_dir / "schedule.json")
    sc = load_scenario("paper_example")
    assert sched.scenario_hash == sc.content_hash()
    assert sorted(sched.agents) == list(range(1, 21))
    a8 = sched.agent(8)
    assert a8.pinned and a8.neighbors == [7]
    assert sched.agent(1).neighbors == [] and sched.agent(1).pinned
    assert sched.table_rel_error <= 1e-4
    with pytest.raises(ValueError, match="agent_id 25"):
        sched.agent(25)


def _run(*args):
    return subprocess.run([sys.executable, "-m", "lpv_core.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


@pytest.mark.parametrize("text, where", [
    ("name: [unclosed", "malformed YAML"),
    ("name: x\nfollowers: 2\n", "missing required key"),
])
def test_bad_scenario_is_one_line_error(tmp_path, text, where):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    r = _run("synth", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert str(f) in lines[0] and where in lines[0]


def test_infeasible_names_point_and_node(tmp_path):
    text = (ROOT / "lpv_core/lpv_core/scenarios/paper_example.yaml").read_text()
    text = text.replace("beta: auto ", "beta: 5.0 ")
    f = tmp_path / "big_beta.yaml"
    f.write_text(text)
    r = _run("synth", str(f), "--out", str(tmp_path / "o"), "-q")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    msg = r.stderr.strip()
    assert "design point rho" in msg and "node" in msg and "largest feasible beta" in msg


def test_unknown_scenario_name():
    r = _run("synth", "no_such_scenario")
    assert r.returncode == 2 and "built-in: paper_example" in r.stderr


def test_help_on_every_verb():
    for verb in ("synth", "simulate", "montecarlo", "sampling", "scenarios"):
        r = _run(verb, "--help")
        assert r.returncode == 0 and "usage: lpv" in r.stdout


def test_max_period_verb_and_its_old_name():
    for verb in ("max-period", "sampling"):
        r = _run(verb, "--help")
        assert r.returncode == 0 and "--tol" in r.stdout, r.stderr
    r = _run("--help")
    assert "max-period" in r.stdout and "sampling" in r.stdout


# ------------------------------------------------------------ lpv run's parts, without ROS
def _bringup(module: str):
    return pytest.importorskip(f"lpv_bringup.{module}",
                               reason="lpv_bringup is not installed (tools/setup.sh)")


def test_run_options_defaults_are_written_once():
    """The parser's defaults are RunOptions' and a parsed command line round-trips."""
    import dataclasses

    options = _bringup("options")
    args = options.build_parser().parse_args(["paper_example"])
    parsed = options.RunOptions.from_args(args)
    assert parsed == options.RunOptions("paper_example")
    for f in dataclasses.fields(options.RunOptions):
        if f.name in vars(args) and f.name != "scenario":
            assert vars(args)[f.name] == f.default, f.name
    args = options.build_parser().parse_args([
        "paper_example", "--agents-per-process", "5", "--no-record", "--gains", "switching",
        "--own-inputs", "--rt-priority", "0", "--timing", "realtime"])
    opts = options.RunOptions.from_args(args)
    assert (opts.agents_per_process, opts.record, opts.gains, opts.shared_inputs,
            opts.rt_priority, opts.timing) == (5, False, "switching", False, 0, "realtime")
    with pytest.raises(SystemExit):
        options.build_parser().parse_args(["paper_example", "--agents-per-process", "-1"])
    errors = _bringup("errors")
    with pytest.raises(errors.RunError, match="need --hosts"):
        options.RunOptions.from_args(options.build_parser().parse_args(
            ["paper_example", "--link-delay", "3"]))
    with pytest.raises(errors.RunError, match="--on-agent-exit"):
        options.RunOptions("paper_example", on_agent_exit="sometimes")


@pytest.mark.parametrize("N, cores, requested, hosts, want", [
    (20, 2, "auto", 0, 20),    # 2 cores: every follower in one process
    (20, 1, "auto", 0, 20),
    (20, 4, "auto", 0, 10),    # two cores beyond plant and recorder: two processes
    (20, 10, "auto", 0, 3),    # ceil(20 / 8)
    (20, 22, "auto", 0, 1),    # N + 2 cores: one process per follower
    (20, 64, 0, 0, 1),         # 0 is auto
    (50, 200, "auto", 0, 3),   # never more than 20 agent processes (discovery)
    (20, 2, 5, 0, 5),          # an explicit count is kept
    (20, 2, "auto", 3, 0),     # hosts: one process per follower host
])
def test_followers_per_process_fits_the_cores(N, cores, requested, hosts, want):
    deployment = _bringup("deployment")
    assert deployment.followers_per_process(N, requested, hosts, cores=cores) == want


def test_usable_cores_are_the_affinity():
    import os

    deployment = _bringup("deployment")
    assert deployment.usable_cores() == len(os.sched_getaffinity(0))


def _run_json(**kw) -> dict:
    run = {"scenario": "paper_example", "status": "done", "reason": None,
           "timing": "lockstep", "mode": "lockstep", "gains": "interpolated",
           "period": 0.005, "steps": 400, "J_live": 40.1, "J_reference": 40.1,
           "J_rel_diff": 0.0, "bound": 60.0, "late_controls": 0, "latency_ms_p99": 1.0,
           "bag": None, "wall_seconds": 3.0, "process_events": [], "integrity_events": []}
    run.update(kw)
    return run


def test_judge_names_every_reason_in_order():
    report = _bringup("run_report")
    res = {"status": "degraded", "reason": "12 late controls"}
    ev = {"name": "agents_6-10", "code": -9, "wall_seconds": 1.5, "action": "restarted"}
    run = _run_json(process_events=[ev], bag="bag", bag_complete=False,
                    bag_missing={"rho": 2})
    status, reason = report.judge(run, res, 0)
    assert status == "degraded"
    parts = reason.split("; ")
    assert parts[0].startswith("1 process exits, first: agents_6-10 exited with code -9")
    assert "12 late controls" in parts and parts[-1].startswith("the bag lost 2 messages")
    assert report.judge(_run_json(), {"status": "done"}, 0) == ("done", None)
    assert report.judge(_run_json(), {"status": "done"}, 3)[0] == "failed"
    assert report.judge(_run_json(J_live=float("nan")), {"status": "done"}, 0)[0] == "diverged"
    assert report.judge(_run_json(), {"status": "timeout", "reason": "x"}, 1) == ("timeout", "x")


def test_run_md_says_what_ran_in_words_and_figures(tmp_path):
    """run.md beside run.json: the status in a sentence, J beside the references and the
    bound (or that there is none), timing, bag, events, the figures of the folder."""
    md_mod = _bringup("run_markdown")
    (tmp_path / "trajectories.png").write_bytes(b"png")
    md = md_mod.run_markdown(_run_json(J_live=40.1, J_reference=40.1, bag="bag",
                                       bag_messages=10, bag_expected=12,
                                       bag_missing={"rho": 2}), tmp_path)
    assert md.startswith("# Live run of paper_example: DONE")
    assert "equals the sampled reference in every bit" in md and "below the bound 60" in md
    assert "| 40.1 | 40.1 |" in md and "2 missing (rho)" in md
    assert "![trajectories.png](trajectories.png)" in md
    assert "this run's horizon is not the paper's" in md  # _run_json has none
    md = md_mod.run_markdown(_run_json(horizon=12.0, J_live=40.076, J_reference=40.076),
                             tmp_path)
    assert "Beside the paper (Section 4): J = 39.7982" in md and "+0.70 %" in md
    md = md_mod.run_markdown(_run_json(), tmp_path, {"design_points": [-1.0, 1.0],
                                                     "performance_bound": 290.74,
                                                     "rho_dot_max": 1.0})
    assert "verified at rho = -1, +1" in md and "guarantees J <= 290.74" in md
    md = md_mod.run_markdown(_run_json(status="degraded", reason="12 late controls",
                                       J_live=41.0, bound=None), tmp_path)
    assert "**DEGRADED**: 12 late controls" in md and "no Theorem 2 guarantee" in md
    md = md_mod.run_markdown({"scenario": "x", "status": "failed", "reason": "boom",
                              "J_live": None}, tmp_path)
    assert "FAILED" in md and "before a cost J could be measured" in md


def test_final_line_says_the_timing(tmp_path):
    report = _bringup("run_report")
    line = report.final_line(_run_json(timing="realtime", mode="realtime"), tmp_path)
    assert line.startswith("paper_example live (realtime, h = 5 ms, 400 steps): DONE")
    assert line.endswith(f"-> {tmp_path / 'run.json'}")
    # a design without a Theorem 2 guarantee says so, not "bound = n/a"
    line = report.final_line(_run_json(bound=None), tmp_path)
    assert "bound = none (the design has no Theorem 2 guarantee)" in line


def _write_ready(path: Path) -> str:
    """Python code that writes ``path`` as the plant does (atomically)."""
    return (f"import json, os, time; p = {str(path)!r}; "
            "open(p + '.tmp', 'w').write(json.dumps({'ready': True, 'wall_time': time.time(), "
            "'timing': 'lockstep', 'steps': 1})); os.replace(p + '.tmp', p)")


def _group(tmp_path: Path):
    processes, cpu_policy = _bringup("processes"), _bringup("cpu_policy")
    return processes.ProcessGroup(tmp_path, dict(__import__("os").environ), {},
                                  cpu_policy.CpuPolicy())


def test_supervisor_learns_readiness_from_the_plant_ready_file(tmp_path):
    """The ready file marks the start (CPU, RSS); an exiting agent is restarted, then left."""
    supervisor = _bringup("supervisor")
    group = _group(tmp_path)
    ready = tmp_path / "plant.ready"
    agent_log = tmp_path / "agents_1-20.log"
    # the plant waits until the agent has exited MAX_RESTARTS + 1 times (its log says so)
    code = (f"import time; from pathlib import Path; end = time.monotonic() + 60\n"
            f"while Path({str(agent_log)!r}).read_text().count('restarted by lpv run') < "
            f"{supervisor.MAX_RESTARTS} and time.monotonic() < end: time.sleep(0.01)\n"
            f"{_write_ready(ready)}\ntime.sleep(0.3)")
    group.start("agents_1-20", "agent", "", {}, cmd=[sys.executable, "-c", "raise SystemExit(3)"])
    plant = group.start("plant_sim", "plant", "", {}, cmd=[sys.executable, "-c", code])
    sup = supervisor.Supervisor(group, ready, "restart", lambda _m: None)
    sup.run(plant, limit=120)
    assert sup.ready is not None and sup.ready["ready"] is True
    actions = [e["action"] for e in sup.events]
    assert actions[:supervisor.MAX_RESTARTS] == ["restarted"] * supervisor.MAX_RESTARTS
    assert all(e["code"] == 3 for e in sup.events)
    assert plant.popen.returncode == 0


def test_a_recorder_that_exits_ends_the_run(tmp_path):
    supervisor, errors = _bringup("supervisor"), _bringup("errors")
    group = _group(tmp_path)
    group.start("recorder", "recorder", "", {}, cmd=[sys.executable, "-c", "pass"])
    plant = group.start("plant_sim", "plant", "", {},
                        cmd=[sys.executable, "-c", "import time; time.sleep(60)"])
    sup = supervisor.Supervisor(group, tmp_path / "plant.ready", "restart", lambda _m: None)
    try:
        with pytest.raises(errors.RunError, match="recorder exited early with code 0"):
            sup.run(plant, limit=120)
        # run.json's process_events names the exit that ended the run
        assert [(e["name"], e["code"], e["action"]) for e in sup.events] == [
            ("recorder", 0, "ended the run")]
    finally:
        _bringup("processes").stop_all(group.procs, grace=0.0)


def test_stop_is_staged(tmp_path):
    """A process that ignores SIGINT gets SIGTERM; one that ignores both gets SIGKILL."""
    processes = _bringup("processes")
    group = _group(tmp_path)
    procs = []
    for name, ignored in (("polite", ()), ("stubborn", ("SIGINT",)),
                          ("deaf", ("SIGINT", "SIGTERM"))):
        marker = tmp_path / f"{name}.up"
        code = ("import signal, time; from pathlib import Path; "
                + "".join(f"signal.signal(signal.{s}, signal.SIG_IGN); " for s in ignored)
                + f"Path({str(marker)!r}).touch(); time.sleep(120)")
        procs.append((group.start(name, "agent", "", {}, cmd=[sys.executable, "-c", code]),
                      marker))
    for p, marker in procs:
        while not marker.exists():  # its handlers are installed
            assert p.alive, p.log.read_text()
            time.sleep(0.01)
    processes.stop_all(group.procs, grace=0.5)
    codes = {p.name: p.popen.returncode for p, _ in procs}
    assert codes["stubborn"] == -15 and codes["deaf"] == -9, codes
    assert codes["polite"] != 0  # KeyboardInterrupt of the default handler


def test_repair_verb(monkeypatch, tmp_path, capsys):
    """`lpv repair BAG` is its own verb (and `lpv analyze --repair` stays)."""
    pytest.importorskip("lpv_bag.bag_repair", reason="lpv_bag is not installed (tools/setup.sh)")
    from importlib import metadata

    from lpv_core import cli

    eps = [metadata.EntryPoint("repair", "lpv_bag.verbs:register_repair", cli.VERB_GROUP)]
    monkeypatch.setattr(metadata, "entry_points", lambda **kw: eps)
    assert cli.main(["repair", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no .mcap file to repair" in err[0]
    assert cli.PLUGIN_VERBS["repair"] == "lpv_bag"


def test_run_network_keywords_build_the_options():
    """run_network(scenario, out, **kwargs) takes RunOptions' fields; `mode` is `gains`."""
    runner = _bringup("runner")
    opts = runner.keyword_options("paper_example", "o", mode="switching", timing="realtime",
                                  agents_per_process=0)
    assert (opts.out, opts.gains, opts.timing, opts.agents_per_process) == (
        "o", "switching", "realtime", 0)
    assert runner.keyword_options("paper_example").out == "out"
    with pytest.raises(TypeError):
        runner.keyword_options("paper_example", "o", no_such_option=1)


@pytest.mark.parametrize("entry", ["schedule.json", "report.md", "run.json",
                                   "logs/gain_server.log", "bag"])
def test_a_link_planted_in_the_output_folder_is_refused(tmp_path, capsys, entry):
    """Issue: files outside OUT were overwritten through links planted in it.  lpv synth
    and lpv run refuse such a folder in one line (exit 2) and the target is untouched."""
    out, victim = tmp_path / "out", tmp_path / "victim.txt"
    victim.write_text("keep me")
    (out / entry).parent.mkdir(parents=True, exist_ok=True)
    (out / entry).symlink_to(victim)
    for verb in (["synth", "paper_example"], ["run", "paper_example", "--horizon", "0.1"]):
        code = main([*verb, "--out", str(out), "-q"])
        err = capsys.readouterr().err.strip().splitlines()
        if verb[0] == "run" and code == 2 and "not installed" in err[-1]:
            continue  # the core without ROS
        assert code == 2 and "is a symbolic link" in err[-1] and entry in err[-1], err
        assert len(err) == 1
    assert victim.read_text() == "keep me"


def test_atomic_writers_never_write_through_a_link(tmp_path):
    """The writers themselves (a link planted after the check): the link is replaced by
    the file, its target untouched, also at the temporary file's name."""
    import os

    from lpv_core.jsondata import write_json_atomic, write_text_atomic

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (tmp_path / "run.json").symlink_to(victim)
    (tmp_path / f".report.md.{os.getpid()}.tmp").symlink_to(victim)
    write_json_atomic(tmp_path / "run.json", {"status": "done"})
    write_text_atomic(tmp_path / "report.md", "# report\n")
    assert victim.read_text() == "keep me"
    assert not (tmp_path / "run.json").is_symlink()
    assert json.loads((tmp_path / "run.json").read_text()) == {"status": "done"}
    assert (tmp_path / "report.md").read_text() == "# report\n"


#: a claim a printed line must not make: a number that is not one, a bound "n/a"
_NOT_A_CLAIM = ("nan", "n/a", "inf")


def _printed(capsys) -> list[str]:
    lines = capsys.readouterr().out.strip().splitlines()
    for ln in lines:
        words = ln.lower().replace("(", " ").replace(")", " ").replace(";", " ").split()
        assert not set(words) & set(_NOT_A_CLAIM), ln
    return lines


def test_synth_lines_state_the_bound_or_that_there_is_none(synth_dir, tmp_path, capsys):
    """Both summary lines of `lpv synth`: the bound where Theorem 2 gives one, else why not."""
    assert main(["synth", "paper_example", "--out", str(tmp_path / "g"), "-q"]) == 0
    first, second = _printed(capsys)
    rep = json.loads((tmp_path / "g" / "report.json").read_text())
    assert f"bound = {rep['bound']:.4f} [guaranteed]" in first
    ff = rep["fixed_fraction"]
    assert second == (f"corners auto (pointwise rate condition): bound {rep['bound']:.4f} "
                      f"(uniform eq. TH3: {rep['bound_uniform']:.4f}); fixed fraction 0.9 "
                      f"would give {ff['bound']:.4f} (uniform: {ff['bound_uniform']:.4f})")
    # no guarantee (Theorem 1 holds, q >> 1): no bound claimed, the reason and the q's said
    assert main(["synth", "small_ring", "--objective", "feasibility", "--out",
                 str(tmp_path / "n"), "-q"]) == 0
    first, second = _printed(capsys)
    rep = json.loads((tmp_path / "n" / "report.json").read_text())
    assert rep["bound"] is None and rep["q"] >= 1
    assert f"q = {rep['q']:.4g}, no Theorem 2 guarantee (sup|rho_dot|" in first
    assert "bound" not in first.split("no Theorem 2 guarantee")[0]
    assert second.startswith("corners auto (pointwise rate condition): no Theorem 2 "
                             f"guarantee (q = {rep['q']:.4g}; uniform eq. TH3: q = "
                             f"{rep['q_uniform']:.4g})")
    assert second.endswith("a guarantee needs q < 1") and "bound" not in second


def test_corners_line_names_a_missing_bound_beside_a_known_one():
    """The pointwise bound holds, the uniform one does not: each said as it is."""
    from lpv_core.cli import _corners_line

    cert = {"rate_condition": "pointwise", "bound": 290.74071, "q": 0.63,
            "bound_uniform": None, "q_uniform": 1.25}
    ff = {"fraction": 0.9, "bound": 363.89, "q": 0.7, "bound_uniform": float("nan"),
          "q_uniform": 0.99}  # no bound although q < 1 (e.g. a chosen q): no q claim
    line = _corners_line("auto", cert, ff)
    assert line == ("corners auto (pointwise rate condition): bound 290.7407 (uniform eq. "
                    "TH3: no Theorem 2 guarantee (q = 1.25 >= 1)); fixed fraction 0.9 would "
                    "give 363.8900 (uniform: no Theorem 2 guarantee)")


def test_simulate_and_montecarlo_lines_of_a_design_without_a_bound(tmp_path, capsys):
    assert main(["simulate", "small_ring", "--objective", "feasibility", "--out",
                 str(tmp_path / "s"), "-q"]) == 0
    (line,) = _printed(capsys)
    assert "no Theorem 2 guarantee" in line and "bound" not in line
    assert main(["montecarlo", "small_ring", "--objective", "feasibility", "--draws", "2",
                 "--out", str(tmp_path / "m"), "-q"]) == 0
    (line,) = _printed(capsys)
    assert "no Theorem 2 guarantee, so no bound to compare with" in line
    assert "all below" not in line
