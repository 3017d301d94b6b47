"""The built-in scenarios and the example files of docs/scenario.md (issue 33).

Every ``yaml`` block of docs/scenario.md is a complete scenario: it loads, validates and
passes the graph analysis (Assumption 1, sigma > 0); a block named like a built-in is
that built-in, so the page cannot drift from what ``lpv scenarios`` lists.  Every line of
``lpv scenarios`` names a scenario that loads, the families by their ``NAME:N`` example.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from lpv_core.cli import main
from lpv_core.errors import ScenarioError
from lpv_core.graphs import analyse_graphs
from lpv_core.limits import Limits
from lpv_core.scenario import builtin_scenarios, load_scenario, scenario_families

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "scenario.md"
_BLOCK = re.compile(r"^```yaml\n(.*?)^```", re.MULTILINE | re.DOTALL)


def _blocks() -> list[str]:
    return _BLOCK.findall(DOC.read_text())


def _same(a, b) -> bool:
    """Equal configurations, numbers to 1e-12 (a YAML literal beside its computed value)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k])
                                                                     for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(
            _same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return bool(np.isclose(a, b, rtol=0, atol=1e-12))
    return a == b


def test_the_page_has_an_example_per_built_in():
    names = [re.search(r"^name: (\S+)", b, re.MULTILINE).group(1) for b in _blocks()]
    for name in builtin_scenarios():
        assert name in names, f"docs/scenario.md has no complete example of {name}"
    for fam in scenario_families():
        assert any(n.startswith(f"{fam}_") for n in names), fam


@pytest.mark.parametrize("k", range(len(_blocks())))
def test_every_example_loads_validates_and_is_what_it_names(k, tmp_path):
    text = _blocks()[k]
    path = tmp_path / "example.yaml"
    path.write_text(text)
    sc = load_scenario(path)
    gd = analyse_graphs(sc)  # Assumption 1 and sigma > 0, as the design checks them
    assert gd.sigma > 0
    if sc.name in builtin_scenarios():  # the page shows the shipped file
        assert sc.content_hash() == load_scenario(sc.name).content_hash()
    fam, _, n = sc.name.rpartition("_")
    if fam in scenario_families():
        assert _same(sc.effective_config(), load_scenario(f"{fam}:{n}").effective_config())
    if sc.name == "ring6_random":
        assert sc.content_hash() == load_scenario(
            ROOT / "tests" / "data" / "ring6_random.yaml").content_hash()


def test_every_listed_scenario_loads(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(builtin_scenarios()) + len(scenario_families())
    for line in lines:
        name = line.split(": ", 1)[0]
        if name.endswith(":N"):  # a family: its example size
            name = re.search(r"e\.g\. (\S+?:\d+)\)", line).group(1)
        sc = load_scenario(name)
        assert sc.N >= 1 and analyse_graphs(sc).sigma > 0


@pytest.mark.parametrize("N", [1, 7, 50])
def test_a_family_of_any_size_loads_by_name(N):
    sc = load_scenario(f"ring_chain:{N}")
    assert sc.N == N and sc.name == f"ring_chain_{N}" and sc.source == f"ring_chain:{N}"


@pytest.mark.parametrize("spec, words", [
    ("ring_chain:0", "needs a number of followers N >= 1"),
    ("ring_chain:x", "needs a number of followers N >= 1"),
    ("ring_chain:", "needs a number of followers N >= 1"),
    ("ring_chain:5000", "exceeds the limit max_followers = 2000"),
    ("no_such_family:5", "no built-in scenario of that name"),
])
def test_a_bad_family_spec_is_one_line(spec, words):
    with pytest.raises(ScenarioError, match=re.escape(words)) as err:
        load_scenario(spec)
    assert "\n" not in str(err.value) and str(err.value).startswith(spec)


def test_a_family_size_beyond_the_limit_is_refused_before_it_is_built():
    assert load_scenario("ring_chain:12", limits=Limits(max_followers=12)).N == 12
    with pytest.raises(ScenarioError, match="max_followers = 11"):
        load_scenario("ring_chain:12", limits=Limits(max_followers=11))
