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
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import ScenarioError

__all__ = [
    "CouplingEdge",
    "Scenario",
    "RhoSignal",
    "load_scenario",
    "scenario_from_dict",
    "builtin_scenarios",
    "expand_msd",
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
    spring acts on both masses, Delta_ij = Delta_ji, errata 11).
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
        """rho(t)."""
        p = self.params
        if self.kind == "cos":
            return p["offset"] + p["amplitude"] * np.cos(p["omega"] * np.asarray(t) + p["phase"])
        if self.kind == "constant":
            return p["value"] + 0.0 * np.asarray(t, dtype=float)
        if self.kind == "ramp":
            return p["start"] + p["rate"] * np.asarray(t, dtype=float)
        return np.interp(t, p["t"], p["rho"])

    def derivative(self, t: float | np.ndarray) -> float | np.ndarray:
        """D rho / dt (right derivative for a table)."""
        p = self.params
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
                k0 = math.ceil((w * 0 + ph) / math.pi - 1)
                k1 = math.floor((w * horizon + ph) / math.pi + 1)
                for k in range(min(k0, k1), max(k0, k1) + 1):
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
    design: dict
    simulation: dict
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
        loading (``lpv synth --corner-fraction``, ``--objective``, ``--backend`` write into
        :attr:`design`): the matrices, both graphs, Gamma, rho(t), the uncertainty model,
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
            "x0": arr(self.x0), "design": self.design, "simulation": self.simulation,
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


# ----------------------------------------------------------------------------- validation


class _V:
    """Validation context: knows the source name and builds one-line errors."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, key, message)

    def mapping(self, obj: Any, key: str, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(obj, dict):
            raise self.fail(key, f"expected a mapping, got {type(obj).__name__}")
        extra = sorted(set(obj) - allowed)
        if extra:
            raise self.fail(f"{key}.{extra[0]}" if key else extra[0],
                            f"unknown key (allowed: {', '.join(sorted(allowed))})")
        missing = sorted(required - set(obj))
        if missing:
            raise self.fail(f"{key}.{missing[0]}" if key else missing[0], "missing required key")
        return obj

    def number(self, obj: Any, key: str, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(obj, bool) or not isinstance(obj, (int, float)):
            raise self.fail(key, f"expected a number, got {obj!r}")
        val = float(obj)
        if not math.isfinite(val):
            raise self.fail(key, f"must be finite, got {obj!r}")
        if positive and val <= 0:
            raise self.fail(key, f"must be positive, got {obj!r}")
        if nonneg and val < 0:
            raise self.fail(key, f"must be non-negative, got {obj!r}")
        return val

    def integer(self, obj: Any, key: str, lo: int | None = None, hi: int | None = None) -> int:
        if isinstance(obj, bool) or not isinstance(obj, int):
            raise self.fail(key, f"expected an integer, got {obj!r}")
        if lo is not None and obj < lo:
            raise self.fail(key, f"must be >= {lo}, got {obj}")
        if hi is not None and obj > hi:
            raise self.fail(key, f"must be <= {hi}, got {obj}")
        return obj

    def matrix(self, obj: Any, key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
        try:
            arr = np.array(obj, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(key, "expected a matrix (equal-length rows of numbers)") from None
        if arr.ndim == 1 and shape[0] is not None and shape[1] == 1:
            arr = arr.reshape(-1, 1)
        if arr.ndim == 0 and shape == (1, 1):
            arr = arr.reshape(1, 1)
        if arr.ndim != 2:
            raise self.fail(key, f"expected a 2-D matrix, got {arr.ndim}-D")
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                raise self.fail(key, f"expected shape {_fmt_shape(shape)}, got "
                                     f"{arr.shape[0]}x{arr.shape[1]}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "contains NaN or infinity")
        return arr

    def vector(self, obj: Any, key: str, length: int | None = None) -> np.ndarray:
        try:
            arr = np.array(obj, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(key, "expected a list of numbers") from None
        if arr.ndim != 1:
            raise self.fail(key, "expected a flat list of numbers")
        if length is not None and arr.size != length:
            raise self.fail(key, f"expected {length} entries, got {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "contains NaN or infinity")
        return arr


def _fmt_shape(shape: tuple[int | None, int | None]) -> str:
    return "x".join("?" if s is None else str(s) for s in shape)


def expand_msd(msd: dict, N: int, v: _V | None = None) -> tuple[dict, list[dict]]:
    """Expand the mass-spring-damper helper into the generic LPV form (eq. dynamic of MSD).

    With state x_i = (alpha_i, alpha_i_dot): A(rho) = [[0, 1], [-kbar(rho)/m, 0]],
    B1 = B2 = [0, 1/m]', and each spring/damper pair (k1, k2) between masses a and b gives
    the two directed edges a -> b and b -> a with C = [k1 k2] and one shared Delta
    (the paper's example, Section 4; errata 13 for the ring closure 20 - 0).

    Returns the ``model`` mapping and the list of coupling edge mappings.
    """
    v = v or _V("<msd>")
    v.mapping(msd, "msd", {"mass", "kbar", "spring", "damper", "springs"}, {"mass", "kbar"})
    mass = v.number(msd["mass"], "msd.mass", positive=True)
    kbar = v.vector(msd["kbar"], "msd.kbar")
    if kbar.size == 0:
        raise v.fail("msd.kbar", "needs at least one coefficient")
    k1 = v.number(msd.get("spring", 0.1), "msd.spring", nonneg=True)
    k2 = v.number(msd.get("damper", 0.1), "msd.damper", nonneg=True)
    springs = msd.get("springs", "ring")
    pairs: list[tuple[int, int, float, float]] = []
    if springs in ("ring", "chain"):
        pairs = [(i - 1, i, k1, k2) for i in range(1, N + 1)]
        if springs == "ring" and N >= 2:
            pairs.append((N, 0, k1, k2))
    elif isinstance(springs, list):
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


def scenario_from_dict(data: Any, source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario mapping and build a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        With the source, the offending key and what is wrong, in one line.
    """
    v = _V(source)
    data = v.mapping(data, "", _TOP_KEYS, {"name", "followers", "communication", "gamma",
                                           "cost", "initial_states"})
    raw = copy.deepcopy(data)
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise v.fail("name", "expected a non-empty string")
    N = v.integer(data["followers"], "followers", lo=1)

    # ---- model: generic form or the mass-spring-damper helper
    if ("model" in data) == ("msd" in data):
        raise v.fail("model", "give exactly one of 'model' (generic LPV form) or 'msd' "
                              "(mass-spring-damper helper)")
    coupling_raw = None
    if "msd" in data:
        model_raw, coupling_raw = expand_msd(data["msd"], N, v)
        if "coupling" in data:
            raise v.fail("coupling", "not allowed with 'msd' (springs define the coupling)")
    else:
        model_raw = v.mapping(data["model"], "model", {"A", "B1", "B2"}, {"A", "B1", "B2"})
    B1 = v.matrix(model_raw["B1"], "model.B1", (None, None))
    n, p = B1.shape
    B2 = v.matrix(model_raw["B2"], "model.B2", (n, None))
    A_list = model_raw["A"]
    if not isinstance(A_list, list) or not A_list:
        raise v.fail("model.A", "expected a non-empty list of coefficient matrices "
                                "(A(rho) = sum_k rho^k A[k])")
    if isinstance(A_list[0], list) and A_list[0] and not isinstance(A_list[0][0], list):
        A_list = [A_list]  # a single constant matrix (rows of numbers), not a list of them
    A_coeffs = [v.matrix(Ak, f"model.A[{k}]", (n, n)) for k, Ak in enumerate(A_list)]

    # ---- coupling graph G^phi
    if coupling_raw is None:
        coup = v.mapping(data.get("coupling", {"edges": []}), "coupling", {"edges"}, {"edges"})
        coupling_raw = coup["edges"]
        if not isinstance(coupling_raw, list):
            raise v.fail("coupling.edges", "expected a list of {from, to, C} mappings")
    coupling: list[CouplingEdge] = []
    seen: set[tuple[int, int]] = set()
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
        group = str(e.get("group", f"edge {j}->{i}"))
        coupling.append(CouplingEdge(j, i, C, group))
    for g in {e.group for e in coupling}:
        qs = {e.C.shape[0] for e in coupling if e.group == g}
        if len(qs) > 1:
            raise v.fail("coupling.edges", f"edges of group {g!r} have different C row counts")

    # ---- communication graph G^c among followers, and pinning
    comm = v.mapping(data["communication"], "communication", {"edges", "pinned"},
                     {"edges", "pinned"})
    comm_edges: list[tuple[int, int]] = []
    if not isinstance(comm["edges"], list):
        raise v.fail("communication.edges", "expected a list of [from, to] pairs")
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
        if (j, i) in comm_edges:
            raise v.fail(key, f"duplicate edge {j} -> {i}")
        comm_edges.append((j, i))
    if not isinstance(comm["pinned"], list) or not comm["pinned"]:
        raise v.fail("communication.pinned", "expected a non-empty list of follower ids")
    pinned = sorted({v.integer(x, "communication.pinned", 1, N) for x in comm["pinned"]})

    # ---- Gamma and rho(t)
    gam = v.vector(data["gamma"], "gamma", 2)
    if not gam[0] < gam[1]:
        raise v.fail("gamma", f"expected [rho_min, rho_max] with rho_min < rho_max, "
                              f"got {list(gam)}")
    gamma = (float(gam[0]), float(gam[1]))
    rho_raw = data.get("rho", {"type": "constant", "value": float(np.mean(gamma))})
    rho = _rho_signal(rho_raw, v)

    # ---- uncertainty Delta(t)
    unc = v.mapping(data.get("uncertainty", {}), "uncertainty",
                    {"class", "model", "value", "hold", "seed", "per"}, set())
    uclass = unc.get("class", "unit_interval")
    if uclass not in _DELTA_CLASSES:
        raise v.fail("uncertainty.class", f"expected one of {sorted(_DELTA_CLASSES)}")
    umodel = unc.get("model", "nominal")
    if umodel not in _DELTA_MODELS:
        raise v.fail("uncertainty.model", f"expected one of {sorted(_DELTA_MODELS)}")
    per = unc.get("per", "spring")
    if per not in ("spring", "edge"):
        raise v.fail("uncertainty.per", "expected 'spring' or 'edge'")
    uvalue = v.number(unc.get("value", 1.0), "uncertainty.value")
    lo = 0.0 if uclass == "unit_interval" else -1.0
    if not lo <= uvalue <= 1.0:
        raise v.fail("uncertainty.value", f"must lie in [{lo:g}, 1] for class {uclass}")
    uncertainty = {
        "class": uclass, "model": umodel, "value": uvalue, "per": per,
        "hold": v.number(unc.get("hold", 0.5), "uncertainty.hold", positive=True),
        "seed": v.integer(unc.get("seed", 0), "uncertainty.seed", lo=0),
    }

    # ---- cost weights of eq. (cost function)
    cost = v.mapping(data["cost"], "cost", {"Q", "R"}, {"Q", "R"})
    Q = v.matrix(cost["Q"], "cost.Q", (n, n))
    R = v.matrix(cost["R"], "cost.R", (p, p))
    for key, M in (("cost.Q", Q), ("cost.R", R)):
        if not np.allclose(M, M.T):
            raise v.fail(key, "must be symmetric")
        if np.linalg.eigvalsh(M).min() <= 0:
            raise v.fail(key, "must be positive definite (Q = Q' > 0, R = R' > 0)")

    # ---- initial states
    x0_raw = data["initial_states"]
    if not isinstance(x0_raw, list) or len(x0_raw) != N + 1:
        got = len(x0_raw) if isinstance(x0_raw, list) else type(x0_raw).__name__
        raise v.fail("initial_states", f"expected N+1 = {N + 1} states (leader first), got {got}")
    x0 = np.array([v.vector(x, f"initial_states[{k}]", n) for k, x in enumerate(x0_raw)])

    design = _design(data.get("design", {}), gamma, v)
    simulation = _simulation(data.get("simulation", {}), v)
    rmin, rmax = rho.range_on(simulation["horizon"])
    tol = 1e-12 * max(1.0, abs(gamma[0]), abs(gamma[1]))
    if rmin < gamma[0] - tol or rmax > gamma[1] + tol:
        raise v.fail("rho", f"rho(t) leaves Gamma = [{gamma[0]:g}, {gamma[1]:g}] on "
                            f"[0, {simulation['horizon']:g}] s (range [{rmin:.4g}, {rmax:.4g}])")

    return Scenario(
        name=name, N=N, A_coeffs=A_coeffs, B1=B1, B2=B2, coupling=coupling,
        comm_edges=comm_edges, pinned=pinned, gamma=gamma, rho=rho, uncertainty=uncertainty,
        Q=Q, R=R, x0=x0, design=design, simulation=simulation,
        description=str(data.get("description", "")), source=source, raw=raw,
    )


def _rho_signal(obj: Any, v: _V) -> RhoSignal:
    if not isinstance(obj, dict) or "type" not in obj:
        raise v.fail("rho", f"expected a mapping with 'type' in {sorted(_RHO_TYPES)}")
    kind = obj["type"]
    if kind not in _RHO_TYPES:
        raise v.fail("rho.type", f"unknown type {kind!r} (expected one of {sorted(_RHO_TYPES)})")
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
        ts = v.vector(obj["t"], "rho.t")
        rs = v.vector(obj["rho"], "rho.rho", ts.size)
        if ts.size < 2 or np.any(np.diff(ts) <= 0) or ts[0] != 0:
            raise v.fail("rho.t", "expected at least two strictly increasing times from 0")
        params = {"t": ts.tolist(), "rho": rs.tolist()}
    return RhoSignal(kind, params)


def _design(obj: Any, gamma: tuple[float, float], v: _V) -> dict:
    v.mapping(obj, "design", {"points", "count", "beta", "corner_fraction", "corners",
                              "rate_condition", "max_points", "objective", "margin", "q",
                              "switching", "table_tol", "backend"}, set())
    points = obj.get("points")
    if points == "auto":
        pass  # searched by the design (lpv_core.pointsearch), up to max_points
    elif points is not None:
        pts = v.vector(points, "design.points")
        if pts.size < 1 or np.any(np.diff(pts) <= 0):
            raise v.fail("design.points", "expected strictly increasing design points")
        for r in pts:
            if not gamma[0] <= r <= gamma[1]:
                raise v.fail("design.points", f"design point {r:g} outside Gamma "
                                              f"[{gamma[0]:g}, {gamma[1]:g}]")
        points = pts.tolist()
    count = v.integer(obj.get("count", 4), "design.count", lo=1)
    beta = obj.get("beta", "auto")
    if beta != "auto":
        b = v.vector(beta if isinstance(beta, list) else [beta], "design.beta")
        if np.any(b <= 0):
            raise v.fail("design.beta", "must be positive")
        beta = b.tolist()
    cf = v.number(obj.get("corner_fraction", 0.9), "design.corner_fraction")
    if not 0 < cf < 1:
        raise v.fail("design.corner_fraction",
                     "must lie in (0, 1) (strict ordering rho_s < underline rho_{s+1} < "
                     "bar rho_s < rho_{s+1})")
    # corners: 'auto' (chosen by the design, lpv_core.corners) or a fixed centred fraction;
    # a lone corner_fraction (the key of earlier versions) keeps meaning a fixed fraction
    corners = obj.get("corners", cf if "corner_fraction" in obj else "auto")
    if corners != "auto":
        corners = v.number(corners, "design.corners")
        if not 0 < corners < 1:
            raise v.fail("design.corners", "expected 'auto' or a fraction in (0, 1)")
        if "corner_fraction" in obj and corners != cf:
            raise v.fail("design.corners", f"conflicts with design.corner_fraction = {cf:g}")
        cf = corners
    rate_condition = obj.get("rate_condition", "pointwise")
    if rate_condition not in ("pointwise", "uniform"):
        raise v.fail("design.rate_condition", "expected 'pointwise' (the proof's rate "
                     "condition along rho(t)) or 'uniform' (eq. condition TH3 as printed)")
    max_points = v.integer(obj.get("max_points", 8), "design.max_points", lo=1, hi=64)
    objective = obj.get("objective", "bound")
    if objective not in ("bound", "feasibility"):
        raise v.fail("design.objective", "expected 'bound' or 'feasibility'")
    switching = obj.get("switching", "nearest")
    if switching not in ("nearest",):
        raise v.fail("design.switching", "expected 'nearest'")
    backend = obj.get("backend", "clarabel")
    if backend not in ("clarabel", "cvxpy"):
        raise v.fail("design.backend", "expected 'clarabel' (conic data built directly) or "
                                       "'cvxpy' (the reference path)")
    q = obj.get("q")
    if q is not None:
        q = v.number(q, "design.q")
        if not 0 <= q < 1:
            raise v.fail("design.q", "must lie in [0, 1)")
    return {
        "points": points, "count": count, "beta": beta, "corner_fraction": cf,
        "corners": corners, "rate_condition": rate_condition, "max_points": max_points,
        "objective": objective, "switching": switching, "q": q, "backend": backend,
        "margin": v.number(obj.get("margin", 1e-6), "design.margin", positive=True),
        "table_tol": v.number(obj.get("table_tol", 1e-5), "design.table_tol", positive=True),
    }


def _choice(value: Any, key: str, options: tuple[str, ...], v: _V) -> str:
    if value not in options:
        raise v.fail(key, f"expected one of {', '.join(repr(o) for o in options)}")
    return value


def _simulation(obj: Any, v: _V) -> dict:
    v.mapping(obj, "simulation", {"horizon", "period", "headway", "max_tracking_error",
                                  "max_control", "max_late_fraction", "on_missing_control",
                                  "gap_steps"}, set())
    late = v.number(obj.get("max_late_fraction", 0.001), "simulation.max_late_fraction",
                    nonneg=True)
    if late > 1:
        raise v.fail("simulation.max_late_fraction", "must lie in [0, 1]")
    return {
        "horizon": v.number(obj.get("horizon", 12.0), "simulation.horizon", positive=True),
        "period": v.number(obj.get("period", 0.005), "simulation.period", positive=True),
        "headway": v.number(obj.get("headway", 1.0), "simulation.headway"),
        # safety limits of a live run: beyond them the plant stops with status 'diverged'
        "max_tracking_error": v.number(obj.get("max_tracking_error", 100.0),
                                       "simulation.max_tracking_error", positive=True),
        "max_control": v.number(obj.get("max_control", 1.0e4), "simulation.max_control",
                                positive=True),
        # realtime: more late controls than this fraction make the run 'degraded'
        "max_late_fraction": late,
        # realtime: what the plant applies for a follower with no fresh u (a dead agent)
        "on_missing_control": _choice(obj.get("on_missing_control", "hold"),
                                      "simulation.on_missing_control", ("hold", "zero"), v),
        # realtime: steps without a fresh u after which a follower is in a gap (logged)
        "gap_steps": v.integer(obj.get("gap_steps", 10), "simulation.gap_steps", lo=1),
    }


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with lpv_core (usable by name)."""
    return sorted(p.stem for p in _SCENARIO_DIR.glob("*.yaml"))


def load_scenario(spec: str | Path) -> Scenario:
    """Load a scenario from a YAML file path or a built-in name such as ``paper_example``.

    Raises
    ------
    ScenarioError
        If the file is missing, is not valid YAML, or fails validation.
    """
    spec = str(spec)
    path = Path(spec)
    if not path.is_file() and not spec.endswith((".yaml", ".yml")) and "/" not in spec:
        res = _SCENARIO_DIR / f"{spec}.yaml"
        if res.is_file():
            text, source = res.read_text(), spec
        else:
            raise ScenarioError(spec, "scenario", "no such file and no built-in scenario of "
                                f"that name (built-in: {', '.join(builtin_scenarios())})")
    else:
        if not path.is_file():
            raise ScenarioError(spec, "scenario", "file not found")
        text, source = path.read_text(), spec
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "yaml"
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(source, where, f"malformed YAML: {problem}") from None
    return scenario_from_dict(data, source)
