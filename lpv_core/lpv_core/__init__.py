# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""lpv_core: the numerical core of gain-scheduled leader-follower tracking (no rclpy).

Design the paper's example, simulate it and compare the cost J of eq. (cost function)
with the bound Theorem 2 guarantees (eq. cost function TH2)::

    import lpv_core as lpv
    d = lpv.synthesize(lpv.load_scenario("paper_example"))
    J = lpv.summary(lpv.simulate_continuous(d))["J"]
    Jh = lpv.summary(lpv.simulate_sampled(d.scenario, *lpv.tables_of(d)))["J"]
    print(f"J = {J:.4f}, sampled {Jh:.4f}, guaranteed bound {d.certificate['bound']:.4f}")

Exported here (each from the module in brackets):

* scenarios [scenario]: :func:`load_scenario` (a built-in name, ``FAMILY:N`` or a YAML
  file), :func:`scenario_from_dict`, :func:`builtin_scenarios`,
  :func:`scenario_families`, :class:`Scenario`;
* the design [design]: :func:`synthesize` (Theorem 1 at every design point, the Lemma 1
  interpolation, the Theorem 2 certificate in ``Design.certificate``), :class:`Design`;
* simulation [simulate]: :func:`simulate_continuous` (exact gains),
  :func:`simulate_sampled` (gain tables, zero-order hold, as the agents run),
  :func:`tables_of`, :func:`open_loop`, :func:`summary`, :class:`SimResult` (t, X, U
  and their shapes), :func:`cost_over` (J of a slice of time), :class:`DeltaSchedule`
  (a Delta(t) other than the scenario's, the ``delta=`` of every simulation);
* schedules [gains]: :func:`schedule_dict` (a design as the sealed ``schedule.json``
  mapping), :func:`load_schedule` (read and verify one; ``Schedule.tables_of`` feeds
  :func:`simulate_sampled`), :class:`Schedule`, :class:`GainTable`;
* :class:`LPVError` [errors]: the base class of every one-line error.

The names are loaded on first use, so ``import lpv_core.wire`` (what a ROS node does)
does not pay for scipy, cvxpy or matplotlib.
"""

from __future__ import annotations

from importlib import import_module

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (a few ms)
if TYPE_CHECKING:  # what a type checker sees; at run time __getattr__ loads them
    from .design import Design, synthesize
    from .errors import LPVError
    from .gains import GainTable, Schedule, load_schedule, schedule_dict
    from .scenario import (
        Scenario,
        builtin_scenarios,
        load_scenario,
        scenario_families,
        scenario_from_dict,
    )
    from .simulate import (
        DeltaSchedule,
        SimResult,
        cost_over,
        open_loop,
        simulate_continuous,
        simulate_sampled,
        summary,
        tables_of,
    )

#: Exported name -> the module of lpv_core that defines it (the same names as __all__).
_EXPORTS = {
    "load_scenario": "scenario", "scenario_from_dict": "scenario",
    "builtin_scenarios": "scenario", "scenario_families": "scenario", "Scenario": "scenario",
    "synthesize": "design", "Design": "design",
    "simulate_continuous": "simulate", "simulate_sampled": "simulate",
    "tables_of": "simulate", "open_loop": "simulate", "summary": "simulate",
    "SimResult": "simulate", "cost_over": "simulate", "DeltaSchedule": "simulate",
    "schedule_dict": "gains", "load_schedule": "gains", "Schedule": "gains",
    "GainTable": "gains",
    "LPVError": "errors",
}

__all__ = [
    "load_scenario", "scenario_from_dict", "builtin_scenarios", "scenario_families", "Scenario",
    "synthesize", "Design",
    "simulate_continuous", "simulate_sampled", "tables_of", "open_loop", "summary",
    "SimResult", "cost_over", "DeltaSchedule",
    "schedule_dict", "load_schedule", "Schedule", "GainTable",
    "LPVError",
]


def __getattr__(name: str) -> object:
    """Load an exported name from its module on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later lookups are plain attribute reads
    return value


def __dir__() -> list[str]:
    """The module's names and the exports not yet loaded (for completion in a notebook)."""
    return sorted(set(globals()) | set(__all__))
