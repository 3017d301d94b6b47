# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Scenario files: the documented YAML schema, validation with one-line errors, and loading.

A scenario describes one instance of the paper's problem: N+1 identical LPV agents
(eq. all agents dymamic), the coupling graph with its C_ij, the communication graph with
its pinned set, the scheduling parameter rho(t) on Gamma, the uncertainty model Delta(t),
the cost weights Q, R (eq. cost function), the initial states, the design grid and the
simulation horizon.  The schema is documented in ``docs/scenario.md``; ``paper_example``
(Section 4 of the paper) ships with the package and is usable by name.
"""

from __future__ import annotations

import copy
import errno
import hashlib
import json
import math
import os
import stat
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import ScenarioError
from .limits import DEFAULT_LIMITS, Limits
from .settings import DesignSettings, SimulationSettings
from .validate import _V, MAX_DESIGN_POINTS, _fmt_list, _kind, _plain, _short

__all__ = [
    "CouplingEdge",
    "Scenario",
    "RhoSignal",
    "load_scenario",
    "scenario_from_dict",
    "builtin_scenarios",
    "scenario_families",
    "expand_msd",
    "DesignSettings",
    "SimulationSettings",
    "MAX_DESIGN_POINTS",
]

_SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
_TOP_KEYS = {
    "name", "description", "followers", "model", "msd", "coupling", "communication",
    "gamma", "rho", "uncertainty", "cost", "initial_states", "design", "simulation",
}
_RHO_TYPES = {"cos", "constant", "ramp", "table"}
_DELTA_MODELS = {"nominal", "constant", "random"}
_DELTA_CLASSES = {"unit_interval", "unit_ball"}


@dataclass(frozen=True)
class CouplingEdge:
    """A directed coupling edge (j, i) of G^phi: agent ``dst`` is influenced by ``src``.

    The interaction is phi_ij(t, x_j - x_i) = Delta_ij(t) C_ij (x_j - x_i)
    (eq. all agents dymamic); ``group`` ties edges that share one Delta (a physical
    spring acts on both masses, Delta_ij = Delta_ji).
    """

    src: int
    dst: int
    C: np.ndarray
    group: str


@dataclass(frozen=True)
class RhoSignal:
    """The scheduling parameter rho(t) and its derivative (Section 2.3, rho: [0,inf) -> Gamma)."""

    kind: str
    params: dict

    def value(self, t: float | np.ndarray) -> float | np.ndarray:
        """rho(t); a float for a float t (:meth:`values`: no numpy call, as each step needs)."""
        p = self.params
        if isinstance(t, (float, int)) and self.kind != "table":
            return self.values((t,))[0]
        if self.kind == "cos":
            return p["offset"] + p["amplitude"] * np.cos(p["omega"] * np.asarray(t) + p["phase"])
        if self.kind == "constant":
            return p["value"] + 0.0 * np.asarray(t, dtype=float)
        if self.kind == "ramp":
            return p["start"] + p["rate"] * np.asarray(t, dtype=float)
        return np.interp(t, p["t"], p["rho"])

    def values(self, ts) -> list[float]:
        """Return rho(t) at each time of ``ts`` (a sequence of floats), as a list of floats.

        The operations of :meth:`value` in its order on Python floats (``math.cos`` for
        numpy's cos, which may differ in the last bit): the plant's step and its
        references call this for the same times (:meth:`lpv_core.model.CoupledPlant.
        step_held`, the published rho(t_k)), so they agree exactly; a table goes
        through ``np.interp``.
        """
        p = self.params
        if self.kind == "cos":
            a, w, ph, off = p["amplitude"], p["omega"], p["phase"], p["offset"]
            return [off + a * math.cos(w * t + ph) for t in ts]
        if self.kind == "constant":
            return [p["value"] + 0.0 * t for t in ts]
        if self.kind == "ramp":
            return [p["start"] + p["rate"] * t for t in ts]
        return np.interp(np.asarray(ts, dtype=float), p["t"], p["rho"]).tolist()

    def closed_form(self) -> tuple[int, tuple[float, float, float, float]] | None:
        """The form :meth:`values` computes, for a compiled step; None for a table.

        ``(kind, (c0, c1, c2, c3))``: kind 0 cos, ``c0 + c1 cos(c2 t + c3)``; 1 constant,
        ``c0 + 0.0 t``; 2 ramp, ``c0 + c1 t`` (``lpv_core._kernels.rk4_held_step``).
        """
        p = self.params
        if self.kind == "cos":
            return 0, (p["offset"], p["amplitude"], p["omega"], p["phase"])
        if self.kind == "constant":
            return 1, (p["value"], 0.0, 0.0, 0.0)
        if self.kind == "ramp":
            return 2, (p["start"], p["rate"], 0.0, 0.0)
        return None

    def derivative(self, t: float | np.ndarray) -> float | np.ndarray:
        """D rho / dt (right derivative for a table); a float for a float t (no numpy call)."""
        p = self.params
        if isinstance(t, (float, int)) and self.kind != "table":
            if self.kind == "cos":
                return -p["amplitude"] * p["omega"] * math.sin(p["omega"] * t + p["phase"])
            return 0.0 * t if self.kind == "constant" else p["rate"] + 0.0 * t
        if self.kind == "cos":
            return -p["amplitude"] * p["omega"] * np.sin(p["omega"] * np.asarray(t) + p["phase"])
        if self.kind == "constant":
            return 0.0 * np.asarray(t, dtype=float)
        if self.kind == "ramp":
            return p["rate"] + 0.0 * np.asarray(t, dtype=float)
        ts, rs = np.asarray(p["t"]), np.asarray(p["rho"])
        slopes = np.diff(rs) / np.diff(ts)
        k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(slopes) - 1)
        return slopes[k]

    def sup_rate(self) -> float:
        """sup_t |d rho/dt|, the left side of eq. (condition TH3)."""
        p = self.params
        if self.kind == "cos":
            return abs(p["amplitude"] * p["omega"])
        if self.kind == "constant":
            return 0.0
        if self.kind == "ramp":
            return abs(p["rate"])
        return float(np.max(np.abs(np.diff(p["rho"]) / np.diff(p["t"]))))

    def range_on(self, horizon: float) -> tuple[float, float]:
        """Exact range of rho(t) over [0, horizon]."""
        p = self.params
        if self.kind == "cos":
            w, ph = p["omega"], p["phase"]
            ts = [0.0, horizon]
            if w != 0:
                # extrema where w t + ph = k pi; two consecutive k inside [0, horizon]
                # reach both +1 and -1, so a long horizon needs no loop over its periods
                lo, hi = sorted((ph / math.pi, (w * horizon + ph) / math.pi))
                if not (math.isfinite(lo) and math.isfinite(hi)) or hi - lo >= 3:
                    a = abs(p["amplitude"])
                    return float(p["offset"] - a), float(p["offset"] + a)
                for k in range(math.ceil(lo) - 1, math.floor(hi) + 2):
                    tk = (k * math.pi - ph) / w
                    if 0 <= tk <= horizon:
                        ts.append(tk)
            vals = self.value(np.array(ts))
            return float(np.min(vals)), float(np.max(vals))
        if self.kind == "table":
            ts = np.asarray(p["t"])
            inside = ts[(ts > 0) & (ts < horizon)]
            vals = self.value(np.concatenate([[0.0, horizon], inside]))
            return float(np.min(vals)), float(np.max(vals))
        vals = self.value(np.array([0.0, horizon]))
        return float(np.min(vals)), float(np.max(vals))


@dataclass
class Scenario:
    """A validated scenario; every matrix is a float64 numpy array.

    Attributes follow the paper's notation: ``N`` followers (node 0 is the leader),
    ``A_coeffs[k]`` the coefficient of rho^k in A(rho), ``B1``, ``B2``, the coupling
    edges with their ``C_ij``, the communication edges (j, i) among followers and the
    ``pinned`` set (g_i = 1), ``Q``, ``R`` of eq. (cost function), ``x0`` (N+1 x n).
    """

    name: str
    N: int
    A_coeffs: list[np.ndarray]
    B1: np.ndarray
    B2: np.ndarray
    coupling: list[CouplingEdge]
    comm_edges: list[tuple[int, int]]
    pinned: list[int]
    gamma: tuple[float, float]
    rho: RhoSignal
    uncertainty: dict
    Q: np.ndarray
    R: np.ndarray
    x0: np.ndarray
    design: DesignSettings
    simulation: SimulationSettings
    description: str = ""
    source: str = "<dict>"
    raw: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        """State dimension of one agent."""
        return self.B1.shape[0]

    @property
    def p(self) -> int:
        """Input dimension of one agent."""
        return self.B1.shape[1]

    @property
    def m(self) -> int:
        """Interaction dimension: columns of B2 (rows of Delta_ij)."""
        return self.B2.shape[1]

    def A(self, rho: float | np.ndarray) -> np.ndarray:
        """A(rho) = sum_k rho^k A_k (the polynomial LPV matrix of eq. all agents dymamic).

        A 1-D array of rho gives the stack of matrices, shape (len(rho), n, n).
        """
        if np.ndim(rho) == 1:
            powers = np.asarray(rho, dtype=float)[:, None] ** np.arange(len(self.A_coeffs))
            return np.einsum("rk,kij->rij", powers, np.asarray(self.A_coeffs))
        out = self.A_coeffs[0].copy()
        for k in range(1, len(self.A_coeffs)):
            out = out + (rho ** k) * self.A_coeffs[k]
        return out

    def effective_config(self) -> dict:
        """The configuration the design and the plant actually use, as plain JSON data.

        Every validated field with its defaults filled in and every override applied since
        loading (``lpv synth --corner-fraction``, ``--objective``, ``--backend`` go through
        :meth:`override_design`): the matrices, both graphs, Gamma, rho(t), the uncertainty model,
        Q, R, x0, the ``design`` and ``simulation`` sections.  The name is included; the
        prose ``description`` and the file the scenario came from are not.
        """
        def arr(a):
            return np.asarray(a, dtype=float).tolist()

        return {
            "name": self.name, "N": self.N,
            "A": [arr(a) for a in self.A_coeffs], "B1": arr(self.B1), "B2": arr(self.B2),
            "coupling": [[e.src, e.dst, arr(e.C), e.group] for e in self.coupling],
            "communication": [[int(j), int(i)] for j, i in self.comm_edges],
            "pinned": sorted(int(i) for i in self.pinned),
            "gamma": [float(g) for g in self.gamma],
            "rho": {"type": self.rho.kind, **self.rho.params},
            "uncertainty": self.uncertainty, "Q": arr(self.Q), "R": arr(self.R),
            "x0": arr(self.x0), "design": self.design.to_dict(),
            "simulation": self.simulation.to_dict(),
        }

    def to_mapping(self) -> dict:
        """The effective configuration as a scenario mapping: loads back to the same hash.

        The generic ``model`` form (a ``msd`` helper expanded), every default and override
        written out, plain JSON data: what a schedule and a bag carry so that they can be
        verified, analysed and replayed with no other file
        (``scenario_from_dict(sc.to_mapping()).content_hash() == sc.content_hash()``).
        """
        def arr(a):
            return np.asarray(a, dtype=float).tolist()

        unc = dict(self.uncertainty)
        return {
            "name": self.name, "description": self.description, "followers": self.N,
            "model": {"A": [arr(a) for a in self.A_coeffs], "B1": arr(self.B1),
                      "B2": arr(self.B2)},
            "coupling": {"edges": [{"from": e.src, "to": e.dst, "C": arr(e.C),
                                    "group": e.group} for e in self.coupling]},
            "communication": {"edges": [[int(j), int(i)] for j, i in self.comm_edges],
                              "pinned": [int(i) for i in self.pinned]},
            "gamma": [float(g) for g in self.gamma],
            "rho": {"type": self.rho.kind, **copy.deepcopy(self.rho.params)},
            "uncertainty": unc, "cost": {"Q": arr(self.Q), "R": arr(self.R)},
            "initial_states": arr(self.x0),
            "design": {k: val for k, val in self.design.to_dict().items() if val is not None},
            "simulation": self.simulation.to_dict(),
        }

    def content_hash(self) -> str:
        """sha256 of the canonical JSON of :meth:`effective_config` (the ``scenario_hash``).

        Two designs that differ in anything that was solved (a CLI override, a default, the
        solver backend) have different hashes; the same configuration reached from another
        file path, with comments or with defaults spelled out, has the same hash.
        """
        text = json.dumps(self.effective_config(), sort_keys=True, separators=(",", ":"),
                          default=_json_default)
        return hashlib.sha256(text.encode()).hexdigest()

    def override_design(self, **changes: Any) -> None:
        """Apply overrides to the design section, validated again (the hash covers them).

        Raises
        ------
        ScenarioError
            If an overridden value is not a valid ``design`` setting.
        """
        self.design = self.design.replace(self.gamma, _V(self.source), **changes)

    def initial_errors(self) -> np.ndarray:
        """e_i(0) = x_0(0) - x_i(0), i = 1..N, as an N x n array."""
        return self.x0[0][None, :] - self.x0[1:]


def _json_default(obj: Any) -> Any:
    """Convert numpy scalars and arrays for the canonical JSON of :meth:`Scenario.content_hash`."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    raise TypeError(f"not JSON data: {type(obj).__name__}")


def expand_msd(msd: dict, N: int, v: _V | None = None) -> tuple[dict, list[dict]]:
    """Expand the mass-spring-damper helper into the generic LPV form (eq. dynamic of MSD).

    With state x_i = (alpha_i, alpha_i_dot): A(rho) = [[0, 1], [-kbar(rho)/m, 0]],
    B1 = B2 = [0, 1/m]', and each spring/damper pair (k1, k2) between masses a and b gives
    the two directed edges a -> b and b -> a with C = [k1 k2] and one shared Delta
    (the paper's example, Section 4; decision: the ring closes 20-0, docs/reproduction.md).

    Returns the ``model`` mapping and the list of coupling edge mappings.
    """
    v = v or _V("<msd>")
    v.mapping(msd, "msd", {"mass", "kbar", "spring", "damper", "springs"}, {"mass", "kbar"})
    mass = v.number(msd["mass"], "msd.mass", positive=True)
    kbar = v.vector(msd["kbar"], "msd.kbar", limit="max_terms")
    if kbar.size == 0:
        raise v.fail("msd.kbar", "needs at least one coefficient")
    k1 = v.number(msd.get("spring", 0.1), "msd.spring", nonneg=True)
    k2 = v.number(msd.get("damper", 0.1), "msd.damper", nonneg=True)
    springs = msd.get("springs", "ring")
    pairs: list[tuple[int, int, float, float]] = []
    if isinstance(springs, str) and springs in ("ring", "chain"):
        count = N + (springs == "ring" and N >= 2)
        if 2 * count > v.limits.max_edges:
            raise v.over("msd.springs", f"the {springs} of N = {N} gives coupling edges",
                         2 * count, "max_edges")
        pairs = [(i - 1, i, k1, k2) for i in range(1, N + 1)]
        if springs == "ring" and N >= 2:
            pairs.append((N, 0, k1, k2))
    elif isinstance(springs, list):
        if 2 * len(springs) > v.limits.max_edges:
            raise v.over("msd.springs", f"{len(springs)} springs give coupling edges",
                         2 * len(springs), "max_edges")
        for idx, s in enumerate(springs):
            key = f"msd.springs[{idx}]"
            if not isinstance(s, list) or len(s) not in (2, 4):
                raise v.fail(key, "expected [a, b] or [a, b, spring, damper]")
            a = v.integer(s[0], key, 0, N)
            b = v.integer(s[1], key, 0, N)
            if a == b:
                raise v.fail(key, f"self-loop at node {a}")
            ka = v.number(s[2], key) if len(s) == 4 else k1
            kb = v.number(s[3], key) if len(s) == 4 else k2
            pairs.append((a, b, ka, kb))
    else:
        raise v.fail("msd.springs", "expected 'ring', 'chain' or a list of [a, b] pairs")
    A_coeffs = []
    for k, c in enumerate(kbar):
        Ak = [[0.0, 1.0 if k == 0 else 0.0], [-c / mass, 0.0]]
        A_coeffs.append(Ak)
    model = {"A": A_coeffs, "B1": [[0.0], [1.0 / mass]], "B2": [[0.0], [1.0 / mass]]}
    edges = []
    for a, b, ka, kb in pairs:
        group = f"spring {min(a, b)}-{max(a, b)}"
        edges.append({"from": a, "to": b, "C": [[ka, kb]], "group": group})
        edges.append({"from": b, "to": a, "C": [[ka, kb]], "group": group})
    return model, edges


def scenario_from_dict(data: Any, source: str = "<dict>",
                       limits: Limits | None = None) -> Scenario:
    """Validate a parsed scenario mapping and build a :class:`Scenario`.

    Parameters
    ----------
    data : Any
        The parsed YAML (plain dicts, lists, numbers and strings).
    source : str
        Named first in every error.
    limits : Limits, optional
        Size limits (default :data:`lpv_core.limits.DEFAULT_LIMITS`), each checked before
        the work that grows with it.

    Raises
    ------
    ScenarioError
        With the source, the offending key and what is wrong, in one line.
    """
    try:
        return _from_dict(data, _V(source, limits))
    except RecursionError:
        raise ScenarioError(source, "scenario", "nested too deeply") from None


def _from_dict(data: Any, v: _V) -> Scenario:
    data = v.mapping(data, "", _TOP_KEYS, {"name", "followers", "communication", "gamma",
                                           "cost", "initial_states"})
    name, description = _names(data, v)
    N = v.integer(data["followers"], "followers", lo=1)
    if N > v.limits.max_followers:
        raise v.over("followers", "N =", N, "max_followers")
    # cheap structural checks of everything of size N first, before any work grows with N
    x0_raw = data["initial_states"]
    if not isinstance(x0_raw, list) or len(x0_raw) != N + 1:
        got = len(x0_raw) if isinstance(x0_raw, list) else _kind(x0_raw)
        raise v.fail("initial_states", f"expected N+1 = {N + 1} states (leader first), got {got}")
    raw = copy.deepcopy(data)
    A_coeffs, B1, B2, coupling_raw = _model(data, N, v)
    n, p = B1.shape
    coupling = _coupling(coupling_raw, N, n, v)
    comm_edges, pinned = _communication(data["communication"], N, v)
    gam = v.vector(data["gamma"], "gamma", 2)
    if not gam[0] < gam[1]:
        raise v.fail("gamma", f"expected [rho_min, rho_max] with rho_min < rho_max, "
                              f"got {_fmt_list(gam)}")
    gamma = (float(gam[0]), float(gam[1]))
    rho = _rho_signal(data.get("rho", {"type": "constant", "value": float(np.mean(gamma))}), v)
    uncertainty = _uncertainty(data.get("uncertainty", {}), v)
    Q, R = _cost(data["cost"], n, p, v)
    # the initial states (their count was checked first)
    x0 = np.array([v.vector(x, f"initial_states[{k}]", n) for k, x in enumerate(x0_raw)])
    design = DesignSettings.from_mapping(data.get("design", {}), gamma, v)
    simulation = SimulationSettings.from_mapping(data.get("simulation", {}), v)
    _check_rho_in_gamma(rho, gamma, simulation.horizon, v)
    return Scenario(
        name=name, N=N, A_coeffs=A_coeffs, B1=B1, B2=B2, coupling=coupling,
        comm_edges=comm_edges, pinned=pinned, gamma=gamma, rho=rho, uncertainty=uncertainty,
        Q=Q, R=R, x0=x0, design=design, simulation=simulation,
        description=description, source=v.source, raw=raw,
    )


def _names(data: dict, v: _V) -> tuple[str, str]:
    """The scenario's name and its prose description."""
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise v.fail("name", "expected a non-empty string")
    if len(name) > 1000:
        raise v.fail("name", f"a name of {len(name)} characters (at most 1000)")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise v.fail("description", f"expected a string, got {_kind(description)}")
    return name, description


def _model(data: dict, N: int, v: _V) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, Any]:
    """A_k, B1, B2 from the generic form or the mass-spring-damper helper.

    Also returns the raw coupling edges: the helper's springs, or the ``coupling`` section's.
    """
    if ("model" in data) == ("msd" in data):
        raise v.fail("model", "give exactly one of 'model' (generic LPV form) or 'msd' "
                              "(mass-spring-damper helper)")
    if "msd" in data:
        model_raw, coupling_raw = expand_msd(data["msd"], N, v)
        if "coupling" in data:
            raise v.fail("coupling", "not allowed with 'msd' (springs define the coupling)")
    else:
        model_raw = v.mapping(data["model"], "model", {"A", "B1", "B2"}, {"A", "B1", "B2"})
        coupling_raw = None
    B1 = v.matrix(model_raw["B1"], "model.B1", (None, None))
    n = B1.shape[0]
    B2 = v.matrix(model_raw["B2"], "model.B2", (n, None))
    A_list = _plain(model_raw["A"])
    if not isinstance(A_list, list) or not A_list:
        raise v.fail("model.A", "expected a non-empty list of coefficient matrices "
                                "(A(rho) = sum_k rho^k A[k])")
    if isinstance(A_list[0], list) and A_list[0] and not isinstance(A_list[0][0], list):
        A_list = [A_list]  # a single constant matrix (rows of numbers), not a list of them
    if len(A_list) > v.limits.max_terms:
        raise v.over("model.A", "a polynomial of", len(A_list), "max_terms")
    A_coeffs = [v.matrix(Ak, f"model.A[{k}]", (n, n)) for k, Ak in enumerate(A_list)]
    if coupling_raw is None:
        coupling_raw = _coupling_list(data.get("coupling", {"edges": []}), v)
    return A_coeffs, B1, B2, coupling_raw


def _coupling_list(obj: Any, v: _V) -> list:
    """The ``coupling.edges`` list (its length checked)."""
    coup = v.mapping(obj, "coupling", {"edges"}, {"edges"})
    edges = coup["edges"]
    if not isinstance(edges, list):
        raise v.fail("coupling.edges", "expected a list of {from, to, C} mappings")
    if len(edges) > v.limits.max_edges:
        raise v.over("coupling.edges", "a list of", len(edges), "max_edges")
    return edges


def _coupling(coupling_raw: list, N: int, n: int, v: _V) -> list[CouplingEdge]:
    """The coupling graph G^phi: edges (j, i) with their C_ij and Delta groups."""
    coupling: list[CouplingEdge] = []
    seen: set[tuple[int, int]] = set()
    group_rows: dict[str, int] = {}
    for idx, e in enumerate(coupling_raw):
        key = f"coupling.edges[{idx}]"
        v.mapping(e, key, {"from", "to", "C", "group"}, {"from", "to", "C"})
        j = v.integer(e["from"], f"{key}.from", 0, N)
        i = v.integer(e["to"], f"{key}.to", 0, N)
        if i == j:
            raise v.fail(key, f"self-loop at node {i} (graphs have no self-loops)")
        if (j, i) in seen:
            raise v.fail(key, f"duplicate edge {j} -> {i}")
        seen.add((j, i))
        C = v.matrix(e["C"], f"{key}.C", (None, n))
        group = e.get("group", f"edge {j}->{i}")
        if isinstance(group, (dict, list)) or group is None:
            raise v.fail(f"{key}.group", f"expected a name, got {_kind(group)}")
        group = str(group)
        rows = group_rows.setdefault(group, C.shape[0])
        if rows != C.shape[0]:
            raise v.fail("coupling.edges", f"edges of group {_short(group)} have different "
                                           f"C row counts ({rows} and {C.shape[0]})")
        coupling.append(CouplingEdge(j, i, C, group))
    return coupling


def _communication(obj: Any, N: int, v: _V) -> tuple[list[tuple[int, int]], list[int]]:
    """The communication graph G^c among followers, and the pinned followers."""
    comm = v.mapping(obj, "communication", {"edges", "pinned"}, {"edges", "pinned"})
    comm_edges: list[tuple[int, int]] = []
    comm_seen: set[tuple[int, int]] = set()
    if not isinstance(comm["edges"], list):
        raise v.fail("communication.edges", "expected a list of [from, to] pairs")
    if len(comm["edges"]) > v.limits.max_edges:
        raise v.over("communication.edges", "a list of", len(comm["edges"]), "max_edges")
    for idx, e in enumerate(comm["edges"]):
        key = f"communication.edges[{idx}]"
        if not isinstance(e, list) or len(e) != 2:
            raise v.fail(key, "expected a [from, to] pair of follower ids")
        j = v.integer(e[0], key, 0, N)
        i = v.integer(e[1], key, 0, N)
        if j == 0 or i == 0:
            raise v.fail(key, "the leader (node 0) takes part only through 'pinned'")
        if i == j:
            raise v.fail(key, f"self-loop at node {i} (graphs have no self-loops)")
        if (j, i) in comm_seen:
            raise v.fail(key, f"duplicate edge {j} -> {i}")
        comm_seen.add((j, i))
        comm_edges.append((j, i))
    if not isinstance(comm["pinned"], list) or not comm["pinned"]:
        raise v.fail("communication.pinned", "expected a non-empty list of follower ids")
    if len(comm["pinned"]) > v.limits.max_edges:
        raise v.over("communication.pinned", "a list of", len(comm["pinned"]), "max_edges")
    pinned = sorted({v.integer(x, "communication.pinned", 1, N) for x in comm["pinned"]})
    return comm_edges, pinned


def _uncertainty(obj: Any, v: _V) -> dict:
    """The uncertainty model Delta(t), defaults filled in."""
    unc = v.mapping(obj, "uncertainty", {"class", "model", "value", "hold", "seed", "per"},
                    set())
    uclass = v.choice(unc.get("class", "unit_interval"), "uncertainty.class", _DELTA_CLASSES,
                      f"expected one of {sorted(_DELTA_CLASSES)}")
    umodel = v.choice(unc.get("model", "nominal"), "uncertainty.model", _DELTA_MODELS,
                      f"expected one of {sorted(_DELTA_MODELS)}")
    per = v.choice(unc.get("per", "spring"), "uncertainty.per", ("spring", "edge"),
                   "expected 'spring' or 'edge'")
    uvalue = v.number(unc.get("value", 1.0), "uncertainty.value")
    lo = 0.0 if uclass == "unit_interval" else -1.0
    if not lo <= uvalue <= 1.0:
        raise v.fail("uncertainty.value", f"must lie in [{lo:g}, 1] for class {uclass}")
    return {
        "class": uclass, "model": umodel, "value": uvalue, "per": per,
        "hold": v.number(unc.get("hold", 0.5), "uncertainty.hold", positive=True),
        "seed": v.integer(unc.get("seed", 0), "uncertainty.seed", lo=0),
    }


def _cost(obj: Any, n: int, p: int, v: _V) -> tuple[np.ndarray, np.ndarray]:
    """Q and R of eq. (cost function), symmetric positive definite."""
    cost = v.mapping(obj, "cost", {"Q", "R"}, {"Q", "R"})
    Q = v.matrix(cost["Q"], "cost.Q", (n, n))
    R = v.matrix(cost["R"], "cost.R", (p, p))
    for key, M in (("cost.Q", Q), ("cost.R", R)):
        if not np.allclose(M, M.T):
            raise v.fail(key, "must be symmetric")
        if np.linalg.eigvalsh(M).min() <= 0:
            raise v.fail(key, "must be positive definite (Q = Q' > 0, R = R' > 0)")
    return Q, R


def _check_rho_in_gamma(rho: RhoSignal, gamma: tuple[float, float], horizon: float,
                        v: _V) -> None:
    """rho(t) must stay in Gamma over the simulation horizon."""
    rmin, rmax = rho.range_on(horizon)
    tol = 1e-12 * max(1.0, abs(gamma[0]), abs(gamma[1]))
    if rmin < gamma[0] - tol or rmax > gamma[1] + tol:
        raise v.fail("rho", f"rho(t) leaves Gamma = [{gamma[0]:g}, {gamma[1]:g}] on "
                            f"[0, {horizon:g}] s (range [{rmin:.4g}, {rmax:.4g}])")


def _rho_signal(obj: Any, v: _V) -> RhoSignal:
    if not isinstance(obj, dict) or "type" not in obj:
        raise v.fail("rho", f"expected a mapping with 'type' in {sorted(_RHO_TYPES)}")
    kind = v.choice(obj["type"], "rho.type", _RHO_TYPES, f"unknown type {_short(obj['type'])} "
                    f"(expected one of {sorted(_RHO_TYPES)})")
    if kind == "cos":
        v.mapping(obj, "rho", {"type", "amplitude", "omega", "phase", "offset"}, {"type"})
        params = {k: v.number(obj.get(k, d), f"rho.{k}")
                  for k, d in (("amplitude", 1.0), ("omega", 1.0), ("phase", 0.0),
                               ("offset", 0.0))}
    elif kind == "constant":
        v.mapping(obj, "rho", {"type", "value"}, {"type", "value"})
        params = {"value": v.number(obj["value"], "rho.value")}
    elif kind == "ramp":
        v.mapping(obj, "rho", {"type", "start", "rate"}, {"type", "start", "rate"})
        params = {"start": v.number(obj["start"], "rho.start"),
                  "rate": v.number(obj["rate"], "rho.rate")}
    else:
        v.mapping(obj, "rho", {"type", "t", "rho"}, {"type", "t", "rho"})
        ts = v.vector(obj["t"], "rho.t", limit="max_table")
        rs = v.vector(obj["rho"], "rho.rho", ts.size, limit="max_table")
        if ts.size < 2 or np.any(np.diff(ts) <= 0) or ts[0] != 0:
            raise v.fail("rho.t", "expected at least two strictly increasing times from 0")
        params = {"t": ts.tolist(), "rho": rs.tolist()}
    return RhoSignal(kind, params)


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with lpv_core (usable by name).

    The YAML files of ``lpv_core/scenarios``; the families of any size
    (:data:`lpv_core.families.FAMILIES`, named ``FAMILY:N``) are
    :func:`scenario_families`.
    """
    return sorted(p.stem for p in _SCENARIO_DIR.glob("*.yaml"))


def scenario_families() -> dict[str, tuple[str, int]]:
    """Built-in families of any size: name -> (description, an example N).

    ``load_scenario(f"{name}:{N}")`` loads the family's scenario with N followers.
    """
    from .families import FAMILIES

    return {name: (desc, n) for name, (_, desc, n) in sorted(FAMILIES.items())}


def _family_scenario(spec: str, name: str, size: str, limits: Limits) -> Scenario:
    """The scenario ``NAME:N`` of a family, N checked before anything of size N is built."""
    from .families import FAMILIES

    try:
        N = int(size)
    except ValueError:
        N = 0
    if N < 1 or size.strip() != size:
        raise ScenarioError(spec, "scenario", f"{name}:N needs a number of followers N >= 1 "
                            f"after the colon (e.g. {name}:{FAMILIES[name][2]}), got "
                            f"{_short(size)}")
    if N > limits.max_followers:
        raise ScenarioError(spec, "followers", f"{N} exceeds the limit max_followers = "
                            f"{limits.max_followers} (allow more with --limit "
                            "max_followers=N)")
    return scenario_from_dict(FAMILIES[name][0](N), spec, limits)


def load_scenario(spec: str | Path, limits: Limits | None = None) -> Scenario:
    """Load a scenario from a YAML file path or a built-in name such as ``paper_example``.

    Parameters
    ----------
    spec : str or Path
        A YAML file, the name of a built-in scenario (:func:`builtin_scenarios`), or a
        family of any size as ``FAMILY:N`` (:func:`scenario_families`, e.g.
        ``ring_chain:50``).
    limits : Limits, optional
        Size limits (default :data:`lpv_core.limits.DEFAULT_LIMITS`): the file size is
        checked before the file is read, each list's length while the YAML is parsed, the
        rest before the work that grows with them.

    Raises
    ------
    ScenarioError
        If the file is missing, not a regular file, unreadable, too large, not UTF-8, not
        valid YAML, uses a YAML alias or a key twice, holds a list longer than the limits
        allow, or fails validation; always one line naming the file.
    """
    limits = limits or DEFAULT_LIMITS
    spec = str(spec)
    from .families import family_of

    fam = family_of(spec) if not os.path.exists(spec) else None  # a file of that name wins
    if fam is not None:
        return _family_scenario(spec, *fam, limits)
    path = _scenario_path(spec)
    source = spec
    text = _read_text(path, source, limits.max_file_bytes)
    try:
        # first the events alone (libyaml's parser when present): aliases, nesting and
        # list lengths are refused before any node is built
        _EventGuard(source, limits).check(yaml.parse(text, Loader=_FAST_LOADER))
        data = yaml.load(text, Loader=_ScenarioLoader)  # noqa: S506 - a SafeLoader subclass
    except ScenarioError:
        raise
    except _DuplicateKey as exc:
        lines = f"on lines {exc.first + 1} and {exc.second + 1}" if exc.first != exc.second \
            else f"twice on line {exc.first + 1}"
        raise ScenarioError(source, f"line {exc.second + 1}",
                            f"duplicate key {_short(exc.key)} {lines} (a key may appear once; "
                            "YAML would keep only the last)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "yaml"
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(source, where, f"malformed YAML: {problem}") from None
    except RecursionError:
        raise ScenarioError(source, "yaml", "malformed YAML: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise ScenarioError(source, "yaml", f"malformed YAML: {_short(str(exc), 200)}") \
            from None
    return scenario_from_dict(data, source, limits)


def _scenario_path(spec: str) -> Path:
    """The file ``spec`` names, or the built-in scenario of that name (nothing is opened)."""
    path = Path(spec)
    try:
        regular = stat.S_ISREG(os.stat(path).st_mode)
        missing = False
    except OSError as exc:
        regular, missing = False, exc.errno == errno.ENOENT
    if not regular and not spec.endswith((".yaml", ".yml")) and "/" not in spec:
        res = _SCENARIO_DIR / f"{spec}.yaml"
        if res.is_file():
            return res
        if missing:
            raise ScenarioError(spec, "scenario", "no such file and no built-in "
                                f"scenario of that name (built-in: "
                                f"{', '.join(builtin_scenarios())}; families: "
                                f"{', '.join(f'{f}:N' for f in scenario_families())})")
    return path  # anything else is reported by _read_text, with its own reason


#: What a scenario file that is not a regular file is, by its stat mode.
_FILE_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
               (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def _os_error(source: str, exc: OSError) -> ScenarioError:
    """One line for a file that cannot be stat'ed or opened, by its reason."""
    reasons = {errno.ENOENT: "file not found",
               errno.ENOTDIR: "file not found (a part of its path is not a directory)",
               errno.ELOOP: "symlink loop (too many levels of symbolic links)",
               errno.EACCES: "cannot read the file: permission denied",
               errno.EPERM: "cannot read the file: permission denied"}
    message = reasons.get(exc.errno or 0)
    if message is None:
        message = f"cannot read the file ({exc.strerror or type(exc).__name__})"
    return ScenarioError(source, "scenario", message)


def _read_text(path: Path, source: str, max_bytes: int) -> str:
    """The file's text: its kind and size checked before reading, UTF-8 decoded, one-line errors.

    Only a regular file is opened, and with ``O_NONBLOCK``, so that a FIFO swapped in
    after the check cannot block the open either; the kind is checked again on the open file.
    """
    def too_large(size: int | str) -> ScenarioError:
        return ScenarioError(source, "scenario", f"file of {size} bytes exceeds the limit "
                             f"max_file_bytes = {max_bytes} (allow more with --limit "
                             "max_file_bytes=N)")

    def not_regular(mode: int) -> ScenarioError:
        if stat.S_ISDIR(mode):
            return ScenarioError(source, "scenario", "is a directory: a scenario is a YAML "
                                 "text file")
        kind = next((name for test, name in _FILE_KINDS if test(mode)), "a special file")
        return ScenarioError(source, "scenario", f"not a regular file ({kind}): a scenario "
                             "is a YAML text file")

    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise not_regular(st.st_mode)
        if st.st_size > max_bytes:
            raise too_large(st.st_size)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        with os.fdopen(fd, "rb") as fh:
            mode = os.fstat(fh.fileno()).st_mode
            if not stat.S_ISREG(mode):  # replaced between the check and the open
                raise not_regular(mode)
            data = fh.read(max_bytes + 1)  # the file may grow between stat and read
    except OSError as exc:
        raise _os_error(source, exc) from None
    if len(data) > max_bytes:
        raise too_large(f"more than {max_bytes}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "scenario", f"not UTF-8 text (byte 0x{data[exc.start]:02x} "
                            f"at offset {exc.start}): a scenario is a YAML text file") from None


#: Deepest nesting of collections in a scenario file (a valid one needs 6: coupling.edges[k].C).
MAX_NESTING = 32

# the lists a scenario may hold, by their place ("*" is any index): the limit, its cap, what
# (initial_states is left to the generic cap: `followers` beyond max_followers is the error)
_EDGES = ("max_edges", lambda lim: lim.max_edges, "a list of more than {cap} entries")
_LIST_LIMITS: dict[tuple, tuple[str, Callable[[Limits], int], str]] = {
    ("coupling", "edges"): _EDGES,
    ("communication", "edges"): _EDGES,
    ("communication", "pinned"): _EDGES,
    ("msd", "springs"): ("max_edges", lambda lim: lim.max_edges // 2,
                         "a list of more than {cap} springs (two coupling edges each)"),
    ("rho", "t"): ("max_table", lambda lim: lim.max_table, "a list of more than {cap} entries"),
    ("rho", "rho"): ("max_table", lambda lim: lim.max_table, "a list of more than {cap} entries"),
    ("msd", "kbar"): ("max_terms", lambda lim: lim.max_terms, "a list of more than {cap} entries"),
    ("initial_states", "*"): ("max_dim", lambda lim: lim.max_dim,
                              "a list of more than {cap} entries"),
}
for _m in (("model", "B1"), ("model", "B2"), ("cost", "Q"), ("cost", "R"),
           ("coupling", "edges", "*", "C")):
    _LIST_LIMITS[_m] = ("max_dim", lambda lim: lim.max_dim, "a matrix of more than {cap} rows")
    _LIST_LIMITS[(*_m, "*")] = ("max_dim", lambda lim: lim.max_dim,
                                "a matrix row of more than {cap} entries")


class _Open:
    """A collection being parsed: its place, its entries so far and the most it may hold."""

    __slots__ = ("parent", "at", "place", "is_map", "count", "cap", "limit", "words", "key")

    def __init__(self, parent: _Open | None, at: Any, place: tuple, is_map: bool) -> None:
        self.parent, self.at, self.place, self.is_map = parent, at, place, is_map
        self.count = 0
        self.cap, self.limit, self.words = 0, "", ""
        self.key: Any = None  # a mapping's last key: the place of the value that follows

    def key_path(self) -> str:
        """Its place in the scenario's key notation, e.g. ``coupling.edges[3].C``."""
        parts, node = [], self
        while node is not None and node.parent is not None:
            parts.append(f"[{node.at}]" if isinstance(node.at, int) else f".{node.at}")
            node = node.parent
        return "".join(reversed(parts)).lstrip(".")


class _EventGuard:
    """Checks the YAML event stream before any node is composed; refuses at the first excess.

    An alias, nesting deeper than :data:`MAX_NESTING`, or a collection with more entries
    than the limits allow at its place (``coupling.edges`` at most ``max_edges``, a matrix
    at most ``max_dim`` rows, any other collection at most the largest list limit) stops
    the parse at that entry, so the cost of a refusal does not grow with the rest of the
    file.  ``nodes`` counts the nodes seen.
    """

    def __init__(self, source: str, limits: Limits) -> None:
        self.source = source
        self.limits = limits
        self.nodes = 0
        self.stack: list[_Open] = []
        biggest = {"max_edges": limits.max_edges, "max_table": limits.max_table,
                   "max_followers": limits.max_followers + 1}
        self.any_limit = max(biggest, key=biggest.__getitem__)
        self.any_cap = biggest[self.any_limit]

    def _open(self, parent: _Open | None, at: Any, is_map: bool) -> _Open:
        """A new collection at key or index ``at`` of ``parent``, with its cap."""
        place = () if parent is None else \
            (*parent.place, "*" if isinstance(at, int) else at)
        entry = _Open(parent, at, place, is_map)
        known = None if is_map else _LIST_LIMITS.get(place)
        if known is None:
            entry.cap, entry.limit = self.any_cap, self.any_limit
        else:
            entry.limit, cap, entry.words = known
            entry.cap = cap(self.limits)
        return entry

    def _over(self, entry: _Open, line: int) -> ScenarioError:
        key = entry.key_path()
        name = entry.limit
        allow = (f"exceeds the limit {name} = {getattr(self.limits, name)} (allow more with "
                 f"--limit {name}=N)")
        if entry.words:
            return ScenarioError(self.source, key, f"{entry.words.format(cap=entry.cap)} {allow}")
        what = "mapping" if entry.is_map else "list"
        return ScenarioError(self.source, key or f"line {line + 1}",
                             f"a {what} of more than {entry.cap} entries {allow}, the most any "
                             "list of a scenario may hold")

    def check(self, events: Iterable[yaml.Event]) -> None:
        """Check the events in order; raise :class:`ScenarioError` at the first excess.

        One tight loop (a scalar costs a count and a comparison): this pass is what every
        refusal above costs, at most the entries up to the excess.
        """
        stack = self.stack
        scalar, seq_start, map_start = yaml.ScalarEvent, yaml.SequenceStartEvent, \
            yaml.MappingStartEvent
        ends = (yaml.SequenceEndEvent, yaml.MappingEndEvent)
        nodes = self.nodes
        try:
            for event in events:
                kind = type(event)
                if kind in ends:
                    stack.pop()
                    continue
                if kind is not scalar and kind is not seq_start and kind is not map_start:
                    if kind is yaml.AliasEvent:
                        raise ScenarioError(self.source, f"line {event.start_mark.line + 1}",
                                            "YAML aliases (*name) are not allowed in a "
                                            "scenario: write the value out")
                    continue  # stream and document events
                nodes += 1
                top, at = None, None
                if stack:
                    top = stack[-1]
                    index = top.count
                    top.count = index + 1
                    if top.is_map:
                        if index % 2 == 0:  # a key: it names the place of the value after it
                            top.key = event.value if kind is scalar else None
                            if index // 2 >= top.cap:
                                raise self._over(top, event.start_mark.line)
                        if kind is scalar:
                            continue
                        at = top.key if index % 2 else None
                    else:
                        if index >= top.cap:
                            raise self._over(top, event.start_mark.line)
                        if kind is scalar:
                            continue
                        at = index
                if kind is not scalar:  # a collection opens
                    if len(stack) >= MAX_NESTING:
                        raise ScenarioError(self.source, f"line {event.start_mark.line + 1}",
                                            f"malformed YAML: nested more than {MAX_NESTING} "
                                            "deep (a scenario needs 6)")
                    stack.append(self._open(top, at, kind is map_start))
        finally:
            self.nodes = nodes


class _DuplicateKey(yaml.constructor.ConstructorError):
    """A mapping key given twice (YAML itself keeps the last silently)."""

    def __init__(self, key: Any, first: int, second: int) -> None:
        super().__init__(None, None, f"duplicate key {key!r}")
        self.key, self.first, self.second = key, first, second


class _UniqueKeys:
    """Constructor mix-in: a mapping's explicit keys must be distinct (any depth)."""

    def construct_mapping(self, node, deep=False):  # noqa: D102 - PyYAML's Constructor API
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # '<<': merged keys may be overridden, as YAML intends
                key = self.construct_object(key_node, deep=True)  # cached for the real pass
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:
                    continue  # unhashable: PyYAML's own error follows
                if first is not key_node:
                    raise _DuplicateKey(key, first.start_mark.line, key_node.start_mark.line)
        return super().construct_mapping(node, deep=deep)


class _NoAliasLoader(_UniqueKeys, yaml.SafeLoader):
    """PyYAML's SafeLoader refusing duplicate keys (:class:`_EventGuard` refuses aliases)."""


if getattr(yaml, "__with_libyaml__", False):
    class _CScenarioLoader(_UniqueKeys, yaml.CSafeLoader):
        """libyaml's SafeLoader refusing duplicate keys (a few times faster than PyYAML's)."""

    _FAST_LOADER: type = yaml.CSafeLoader
    _ScenarioLoader: type = _CScenarioLoader
else:  # pragma: no cover - PyYAML built without libyaml
    _FAST_LOADER = yaml.SafeLoader
    _ScenarioLoader = _NoAliasLoader
