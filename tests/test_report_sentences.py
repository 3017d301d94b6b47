"""run.md and report.md in words: no NaN or inf in a sentence, no guarantee the numbers deny.

Three designs (issue 33): the paper's example (Theorem 2 guaranteed with a rate limit),
``tests/data/ring6_random.yaml`` (Theorem 1 everywhere, no Theorem 2 guarantee: q >> 1)
and the same with ``objective: theorem2`` (guaranteed with one Y, so no rate condition).
Each is written as ``lpv synth`` writes it and read back with :func:`load_schedule`, so
run.md sees the schedule exactly as the runner passes it (NaN where schedule.json has
null); run.json comes from :func:`lpv_bringup.run_report.figures` with a plant result
that ends done, degraded or diverged.  No ROS process is started.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lpv_core.design import synthesize
from lpv_core.gains import load_schedule, schedule_dict
from lpv_core.report import report_markdown, synthesis_report, write_json
from lpv_core.scenario import load_scenario

RING6 = Path(__file__).parent / "data" / "ring6_random.yaml"
#: a number a sentence must never carry
_NOT_A_NUMBER = re.compile(r"\b(nan|inf|infinity)\b", re.IGNORECASE)


def _bringup(module: str):
    return pytest.importorskip(f"lpv_bringup.{module}",
                               reason="lpv_bringup is not installed (tools/setup.sh)")


def _design(tmp_path_factory, spec, **overrides):
    sc = load_scenario(spec)
    if overrides:
        sc.override_design(**overrides)
    d = synthesize(sc)
    folder = tmp_path_factory.mktemp(sc.name)
    write_json(folder / "schedule.json", schedule_dict(d))
    return d, load_schedule(folder / "schedule.json")


@pytest.fixture(scope="module")
def designs(tmp_path_factory):
    """name -> (Design, Schedule read back) for the three kinds of certificate."""
    return {"rate": _design(tmp_path_factory, "paper_example"),
            "none": _design(tmp_path_factory, RING6),
            "constant": _design(tmp_path_factory, RING6, objective="theorem2")}


def test_the_three_designs_are_what_the_tests_need(designs):
    """The certificates behind the sentences, checked rather than assumed."""
    d, _ = designs["rate"]
    assert d.certificate["guaranteed"] and d.certificate["q"] < 1
    assert 0 < d.certificate["rho_dot_max"] < float("inf")
    d, sched = designs["none"]
    assert not d.certificate["guaranteed"] and d.certificate["q"] >= 1
    assert d.certificate["bound"] is None
    assert max(s.max_eig_pi for s in d.solutions) < -d.scenario.design.margin / 2
    assert sched.raw["performance_bound"] is None  # and NaN in the Schedule
    d, _ = designs["constant"]
    assert d.certificate["guaranteed"] and d.certificate["rho_dot_max"] == float("inf")


def _sentences(md: str) -> list[str]:
    """The prose of a markdown text: every line that is not a table row or an image."""
    return [ln for ln in md.splitlines()
            if ln.strip() and not ln.lstrip().startswith(("|", "!["))]


def _run(designs, kind: str, status: str = "done", reason: str | None = None,
         J: float | None = None) -> tuple[dict, dict]:
    """run.json as lpv run writes it (figures + judge), and the design mapping run.md gets."""
    report = _bringup("run_report")
    d, sched = designs[kind]
    sc = d.scenario
    h, T = sc.simulation.period, sc.simulation.horizon
    J_ref = report.reference(sc, sched, "interpolated", h, T)
    res = {"status": status, "reason": reason, "J": J_ref if J is None else J,
           "steps": int(round(T / h)), "late_controls": 0 if status == "done" else 25,
           "late_fraction": 0.0 if status == "done" else 0.002}
    run = report.figures(sc, sched, res, timing="lockstep", gains="interpolated", h=h, T=T,
                         say=lambda _s: None)
    run["status"], run["reason"] = report.judge(run, res, 0)
    design = {k: getattr(sched, k) for k in ("design_points", "performance_bound",
                                             "rho_dot_max")}  # as runner._write passes it
    return run, design


@pytest.mark.parametrize("kind", ["rate", "none", "constant"])
def test_run_md_carries_no_nan_and_claims_only_what_holds(designs, kind, tmp_path):
    md_mod = _bringup("run_markdown")
    run, design = _run(designs, kind)
    md = md_mod.run_markdown(run, tmp_path, design)
    for line in _sentences(md):
        assert not _NOT_A_NUMBER.search(line), line
    cert = designs[kind][0].certificate
    if kind == "none":
        assert "carries no Theorem 2 guarantee" in md
        assert "Theorem 2 guarantees" not in md and "below the bound" not in md
        assert "| none |" in md  # the bound column of the J table
    else:
        assert f"Theorem 2 guarantees J <= {cert['bound']:.6g}" in md
        assert "no Theorem 2 guarantee" not in md
        assert "below the bound" in md  # J_live = J_reference, below a certified bound
    if kind == "rate":
        assert f"for sup|rho_dot| <= {cert['rho_dot_max']:.4g}" in md
    if kind == "constant":
        assert "for any rho(t) in Gamma" in md


@pytest.mark.parametrize("kind", ["rate", "none"])
def test_run_md_of_a_degraded_run_says_so(designs, kind, tmp_path):
    md_mod = _bringup("run_markdown")
    run, design = _run(designs, kind, status="degraded", reason="25 late controls")
    assert run["status"] == "degraded"
    md = md_mod.run_markdown(run, tmp_path, design)
    assert "**DEGRADED**: 25 late controls" in md.splitlines()[2]
    for line in _sentences(md):
        assert not _NOT_A_NUMBER.search(line), line
    if kind == "rate":  # a bound is there, and the sentence limits what it says of this run
        assert "the run ended degraded (25 late controls)" in md
    else:
        assert "Theorem 2 guarantees" not in md


def test_run_md_of_a_diverged_run_compares_nothing(designs, tmp_path):
    md_mod = _bringup("run_markdown")
    run, design = _run(designs, "rate", status="diverged", reason="J is not finite",
                       J=float("inf"))
    md = md_mod.run_markdown(run, tmp_path, design)
    assert "**DIVERGED**" in md and "J_live is not finite" in md
    assert "below the bound" not in md and "ABOVE" not in md
    for line in md.splitlines():  # tables too: "not finite", never "inf"
        assert not _NOT_A_NUMBER.search(line), line


@pytest.mark.parametrize("kind", ["rate", "none", "constant"])
def test_report_md_certifies_a_rate_only_where_q_is_below_one(designs, kind):
    d, _ = designs[kind]
    rep = synthesis_report(d, "clarabel", 0.0)
    md = report_markdown(rep)
    for line in md.splitlines():
        assert not _NOT_A_NUMBER.search(line), line
    row = next(ln for ln in md.splitlines() if ln.startswith("| sup abs(rho_dot) certified"))
    corrected, paper = [c.strip() for c in row.strip("|").split("|")][1:3]
    cert = d.certificate
    assert corrected.startswith("none") != cert["guaranteed"]
    assert paper.startswith("none") != cert["guaranteed_paper_formula"]
    if not cert["guaranteed_paper_formula"]:
        assert f"q = {cert['q_paper_formula']:.4g} >= 1" in paper
    if kind == "none":
        assert "**No guarantee claimed**" in md and "Guarantee holds" not in md


#: run.json of a realtime run as the plant's record gives it (no design needed).
_REALTIME = {"scenario": "small_ring", "status": "done", "timing": "realtime",
             "gains": "interpolated", "period": 0.005, "steps": 18000, "J_live": 37.7,
             "J_reference": 37.6, "bound": 37.8, "late_controls": 7,
             "late_fraction": 0.0001, "latency_ms_p50": 0.4, "latency_ms_p99": 2.1,
             "latency_ms_max": 3.0, "steps_per_second": 200.0, "overruns": 0,
             "windows": [{"t0": 0.0, "t1": 60.0, "late_controls": 3, "late_fraction": 1e-4,
                          "latency_ms_p50": 0.4, "latency_ms_p99": 2.1},
                         {"t0": 60.0, "t1": 90.0, "late_controls": 4,
                          "late_fraction": 1e-4, "latency_ms_p50": 0.5,
                          "latency_ms_p99": 3.0}],
             "missed_per_agent": {"1": 2, "2": 0, "3": 5, "4": 0},
             "u_age_steps_max": {"1": 2, "2": 1, "3": 4, "4": 1}}


def test_run_md_of_a_realtime_run_names_its_timing_figure(tmp_path):
    """timing.png, drawn beside run.json for a realtime run, is named in run.md's prose."""
    from lpv_core.plots import timing_figure

    md_mod = _bringup("run_markdown")
    timing_figure(_REALTIME, tmp_path / "timing.png")  # as runner._write draws it
    md = md_mod.run_markdown(_REALTIME, tmp_path)
    prose = [ln for ln in _sentences(md) if "timing.png" in ln]
    assert len(prose) == 1 and "latency" in prose[0] and "u age" in prose[0], prose
    assert md.index(prose[0]) > md.index("## Timing")  # in the Timing section
    assert "![timing.png](timing.png)" in md  # and shown with the figures
    for line in _sentences(md):
        assert not _NOT_A_NUMBER.search(line), line
    # a lockstep run names no timing figure, even with a stale one in its folder
    md = md_mod.run_markdown({**_REALTIME, "timing": "lockstep"}, tmp_path)
    assert not any("timing.png" in ln and "draws" in ln for ln in _sentences(md))
    # nor a realtime run whose figure is not there
    md = md_mod.run_markdown(_REALTIME, tmp_path / "elsewhere")
    assert "timing.png" not in md
