# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The Python API of ``lpv_core``: the five-line example runs and its numbers hold.

The example is read from the package docstring (the one place it is written; docs/api.md
must show the same lines) and executed on the paper's example: the design must carry a
verified Theorem 2 guarantee and the simulated costs J (eq. cost function) must stay
below its bound (eq. cost function TH2).  The exports load lazily, so importing
``lpv_core`` (or a module a ROS node uses) pulls in no solver or plotting library.
"""

from __future__ import annotations

import ast
import contextlib
import io
import json
import math
import os
import pickle
import subprocess
import sys
import textwrap
from importlib import import_module
from pathlib import Path

import pytest

import lpv_core

ROOT = Path(__file__).resolve().parents[1]
#: Libraries the bare ``import lpv_core`` (and a node's imports) must not load.
HEAVY = ("scipy", "cvxpy", "clarabel", "matplotlib", "yaml")


def example() -> list[str]:
    """The lines of the example in the package docstring (the block after ``::``)."""
    lines = lpv_core.__doc__.splitlines()
    start = next(k for k, line in enumerate(lines) if line.rstrip().endswith("::")) + 1
    block = []
    for line in lines[start:]:
        if block and not line.startswith("    "):
            break
        if line.strip():
            block.append(line[4:])
    return block


@pytest.fixture(scope="module")
def ran() -> dict:
    """The namespace of the example after running it, with what it printed (``out``)."""
    code = "\n".join(example())
    ns: dict = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "<lpv_core example>", "exec"), ns)
    ns["out"] = out.getvalue()
    return ns


def test_example_is_five_lines_and_in_the_docs() -> None:
    """The docstring holds five lines of example; docs/api.md shows exactly them."""
    lines = example()
    assert len(lines) == 5 and lines[0] == "import lpv_core as lpv"
    docs = (ROOT / "docs" / "api.md").read_text()
    assert "```python\n" + "\n".join(lines) + "\n```" in docs


def test_example_design_is_certified_and_the_simulations_stay_below_its_bound(ran) -> None:
    """Theorem 2 guarantees a finite bound; J of both closed loops is below it."""
    d, J, Jh = ran["d"], ran["J"], ran["Jh"]
    cert = d.certificate
    assert isinstance(d, lpv_core.Design) and d.scenario.name == "paper_example"
    assert cert["guaranteed"] and cert["verified"] and cert["q"] < 1
    assert math.isfinite(cert["bound"]) and cert["bound"] > 0
    assert 0 < J <= cert["bound"] and 0 < Jh <= cert["bound"]
    assert Jh == pytest.approx(J, rel=0.05)  # h = 5 ms is close to the continuous loop
    assert ran["out"].startswith(f"J = {J:.4f}, sampled {Jh:.4f}, guaranteed bound ")


def test_loaded_schedule_simulates_as_the_design(ran, tmp_path: Path) -> None:
    """schedule_dict -> file -> load_schedule -> simulate_sampled gives the example's J."""
    d, Jh = ran["d"], ran["Jh"]
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(lpv_core.schedule_dict(d)))
    sched = lpv_core.load_schedule(path)
    assert isinstance(sched, lpv_core.Schedule) and sched.N == d.scenario.N
    assert sched.performance_bound == pytest.approx(d.certificate["bound"])
    res = lpv_core.simulate_sampled(d.scenario, *sched.tables_of())
    assert isinstance(res, lpv_core.SimResult) and lpv_core.summary(res)["J"] == Jh
    with pytest.raises(lpv_core.LPVError, match="mode 'both'"):
        sched.tables_of("both")


def test_errors_derive_from_the_exported_base() -> None:
    """A bad scenario is an LPVError (one line), caught by the exported base class."""
    with pytest.raises(lpv_core.LPVError) as err:
        lpv_core.load_scenario("no_such_scenario")
    assert "\n" not in str(err.value)
    assert "paper_example" in lpv_core.builtin_scenarios()


def test_exports_resolve_to_their_modules() -> None:
    """Every name of __all__ is its module's object; the type checker sees the same map."""
    exports = lpv_core._EXPORTS
    assert list(lpv_core.__all__) == list(exports)
    for name, module in exports.items():
        assert getattr(lpv_core, name) is getattr(import_module(f"lpv_core.{module}"), name)
    assert set(lpv_core.__all__) <= set(dir(lpv_core))
    with pytest.raises(AttributeError, match="no_such_name"):
        lpv_core.no_such_name  # noqa: B018
    tree = ast.parse(Path(lpv_core.__file__).read_text())
    seen = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            for imp in node.body:
                seen.update({a.name: imp.module for a in imp.names})
    assert seen == exports


def _python(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "lpv_core"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=120)


def test_import_stays_light() -> None:
    """``import lpv_core`` loads nothing heavy, nor do the modules a node imports."""
    r = _python(f"""
        import sys
        import lpv_core
        bare = sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY + ("numpy",)!r})
        import lpv_core.gains, lpv_core.integrity, lpv_core.wire
        node = sorted(m for m in sys.modules if m.split(".")[0] in {HEAVY!r})
        print(lpv_core.__file__, bare, node)
    """)
    assert r.returncode == 0, r.stderr
    where, rest = r.stdout.split(maxsplit=1)
    assert str(ROOT / "lpv_core") in where and rest.split() == ["[]", "[]"], r.stdout


def test_moved_names_stay_importable() -> None:
    """The gain table and the schedule parser moved to gaintable; the old imports work."""
    from lpv_core import gains, gaintable, wire
    from lpv_core.gains import AgentSchedule, GainTable, Schedule, schedule_from_dict

    assert GainTable is gaintable.GainTable and Schedule is gaintable.Schedule
    assert AgentSchedule is gaintable.AgentSchedule
    assert schedule_from_dict is gaintable.schedule_from_dict is wire.schedule_from_dict
    assert set(gains.__all__) >= {"GainTable", "Schedule", "load_schedule", "schedule_dict"}


def test_template_cache_is_the_solvers_and_travels_with_the_data() -> None:
    """One cache per LMIData, made by the solver, kept across calls and across a pickle."""
    from lpv_core.graphs import analyse_graphs
    from lpv_core.lmi import LMIData
    from lpv_core.solver import TemplateCache, template_cache

    sc = lpv_core.load_scenario("paper_example")
    gd = analyse_graphs(sc)
    data = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    cache = template_cache(data)
    assert isinstance(cache, TemplateCache) and template_cache(data) is cache
    other = LMIData.build(gd, sc.B1, sc.B2, sc.Q, sc.R)
    assert template_cache(other) is not cache
    tpl, seconds = cache.get(data, None, 1e-6, [sc.A(0.0)])
    assert seconds > 0 and cache.get(data, None, 1e-6, [sc.A(0.0)]) == (tpl, 0.0)
    copy = pickle.loads(pickle.dumps(data))  # as a forked design worker receives it
    tpl2, seconds2 = template_cache(copy).get(copy, None, 1e-6, [sc.A(0.0)])
    assert seconds2 == 0.0 and tpl2.free == tpl.free and tpl2.nvar == tpl.nvar


def test_api_page_runs_as_a_doctest(tmp_path: Path, monkeypatch) -> None:
    """docs/api.md's notebook steps (another Delta, one follower, J of a slice) run as
    written; the figure it saves lands in the working folder."""
    import doctest

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLCONFIGDIR", str(tmp_path / "mpl"))
    result = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False,
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                              verbose=False, report=True)
    assert result.attempted >= 10 and result.failed == 0
    assert (tmp_path / "follower_2.png").stat().st_size > 0


def test_cost_over_slices_add_up_to_J() -> None:
    """cost_over of eq. (cost function): the whole run is J, slices add up, an empty one is 0."""
    sc = lpv_core.load_scenario("small_ring")
    d = lpv_core.synthesize(sc)
    res = lpv_core.simulate_sampled(sc, *lpv_core.tables_of(d))
    whole = lpv_core.cost_over(res, sc)
    assert whole == pytest.approx(res.J, rel=0.01)
    parts = [lpv_core.cost_over(res, sc, a, b) for a, b in ((0, 1), (1, 4), (4, 6))]
    assert sum(parts) == pytest.approx(whole, rel=1e-9) and min(parts) > 0
    assert lpv_core.cost_over(res, sc, 2.0, 2.0) == 0.0


def test_a_different_delta_changes_the_run_not_the_design() -> None:
    """delta= of every simulation: a constant Delta moves J, the nominal one is the default."""
    sc = lpv_core.load_scenario("small_ring")
    d = lpv_core.synthesize(sc)
    tabs = lpv_core.tables_of(d)
    nominal = lpv_core.DeltaSchedule(sc, model="nominal")
    J0 = lpv_core.simulate_sampled(sc, *tabs, delta=nominal).J
    J1 = lpv_core.simulate_sampled(sc, *tabs, delta=lpv_core.DeltaSchedule(
        sc, model="constant", value=0.0)).J
    assert J0 != J1 and max(J0, J1) <= d.certificate["bound"]
    assert lpv_core.DeltaSchedule is import_module("lpv_core.model").DeltaSchedule


def test_the_readme_shows_the_example_and_names_what_is_exported() -> None:
    """README's Python API block is the docstring's; its next-steps sentence holds."""
    import re

    readme = (ROOT / "README.md").read_text()
    assert "```python\n" + "\n".join(example()) + "\n```" in readme
    section = readme[readme.index("### Python API"):readme.index("## Reproducing the paper")]
    for name in re.findall(r"lpv\.(\w+)\(", section):
        assert name in lpv_core.__all__, name
    delta = re.search(r"`delta=(lpv\.DeltaSchedule\([^`]*\))`", section.replace("\n", " "))
    assert delta is not None, section
    sc = lpv_core.load_scenario("small_ring")
    made = eval(delta.group(1), {"lpv": lpv_core, "sc": sc})  # noqa: S307 - the README's
    assert isinstance(made, lpv_core.DeltaSchedule)
    assert "docs/api.md" in section
