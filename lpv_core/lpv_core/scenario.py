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
from .limits import DEFAULT_LIMITS, Limits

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
#: Most design points (``design.count``, ``design.points``, ``design.max_points``, beta).
MAX_DESIGN_POINTS = 64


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
    """Validation context: knows the source name and the limits, builds one-line errors."""

    def __init__(self, source: str, limits: Limits | None = None) -> None:
        self.source = source
        self.limits = limits or DEFAULT_LIMITS

    def fail(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, key, message)

    def over(self, key: str, what: str, got: int, limit: str) -> ScenarioError:
        """The error for an input beyond a limit, saying how to allow it."""
        value = getattr(self.limits, limit)
        return self.fail(key, f"{what} {got} exceeds the limit {limit} = {value} "
                              f"(allow more with --limit {limit}=N)")

    def mapping(self, obj: Any, key: str, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(obj, dict):
            raise self.fail(key, f"expected a mapping, got {_kind(obj)}")
        extra = sorted((k for k in obj if k not in allowed), key=str)
        if extra:
            raise self.fail(f"{key}.{extra[0]}" if key else str(extra[0]),
                            f"unknown key (allowed: {', '.join(sorted(allowed))})")
        missing = sorted(required - set(obj))
        if missing:
            raise self.fail(f"{key}.{missing[0]}" if key else missing[0], "missing required key")
        return obj

    def choice(self, obj: Any, key: str, options, message: str) -> str:
        """A string among ``options`` (unhashable or non-string values are refused too)."""
        if not isinstance(obj, str) or obj not in options:
            raise self.fail(key, message)
        return obj

    def number(self, obj: Any, key: str, positive: bool = False, nonneg: bool = False) -> float:
        if not _is_number(obj):
            raise self.fail(key, f"expected a number, got {_short(obj)}")
        try:
            val = float(obj)
        except OverflowError:
            val = math.inf
        if not math.isfinite(val):
            raise self.fail(key, f"must be finite, got {_short(obj)}")
        if positive and val <= 0:
            raise self.fail(key, f"must be positive, got {_short(obj)}")
        if nonneg and val < 0:
            raise self.fail(key, f"must be non-negative, got {_short(obj)}")
        return val

    def integer(self, obj: Any, key: str, lo: int | None = None, hi: int | None = None) -> int:
        if isinstance(obj, (bool, np.bool_)) or not isinstance(obj, (int, np.integer)):
            raise self.fail(key, f"expected an integer, got {_short(obj)}")
        obj = int(obj)
        if lo is not None and obj < lo:
            raise self.fail(key, f"must be >= {lo}, got {_short(obj)}")
        if hi is not None and obj > hi:
            raise self.fail(key, f"must be <= {hi}, got {_short(obj)}")
        return obj

    def _floats(self, obj: Any, key: str, message: str) -> np.ndarray:
        """Nested lists of numbers (sizes already checked) as a float64 array."""
        try:
            return np.array(obj, dtype=float)
        except OverflowError:
            raise self.fail(key, "contains NaN or infinity (a number too large for float64)") \
                from None
        except (TypeError, ValueError):
            raise self.fail(key, message) from None

    def matrix(self, obj: Any, key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
        message = "expected a matrix (equal-length rows of numbers)"
        obj = _plain(obj)
        limit = self.limits.max_dim
        if not _is_number(obj):
            if not isinstance(obj, list):
                raise self.fail(key, f"{message}, got {_kind(obj)}")
            if len(obj) > limit:
                raise self.over(key, "a matrix of", len(obj), "max_dim")
            for row in obj:
                if _is_number(row):
                    continue
                if not isinstance(row, list):
                    raise self.fail(key, f"{message}, got a row that is {_kind(row)}")
                if len(row) > limit:
                    raise self.over(key, "a matrix row of", len(row), "max_dim")
                bad = next((x for x in row if not _is_number(x)), None)
                if bad is not None or any(not _is_number(x) for x in row):
                    raise self.fail(key, f"{message}, got an entry that is {_kind(bad)}")
        arr = self._floats(obj, key, message)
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

    def vector(self, obj: Any, key: str, length: int | None = None,
               limit: str = "max_dim") -> np.ndarray:
        """A flat list of finite numbers, at most the limit ``limit`` long.

        ``limit`` names a :class:`~lpv_core.limits.Limits` field, or is ``"design"``
        (at most :data:`MAX_DESIGN_POINTS`).
        """
        obj = _plain(obj)
        if not isinstance(obj, list):
            raise self.fail(key, f"expected a list of numbers, got {_kind(obj)}")
        cap = MAX_DESIGN_POINTS if limit == "design" else getattr(self.limits, limit)
        if len(obj) > cap:
            if limit == "design":
                raise self.fail(key, f"{len(obj)} entries, more than {MAX_DESIGN_POINTS}")
            raise self.over(key, "a list of", len(obj), limit)
        bad = next((x for x in obj if not _is_number(x)), None)
        if bad is not None or any(not _is_number(x) for x in obj):
            if isinstance(bad, list):
                raise self.fail(key, "expected a flat list of numbers")
            raise self.fail(key, f"expected a list of numbers, got an entry that is {_kind(bad)}")
        arr = self._floats(obj, key, "expected a list of numbers")
        if length is not None and arr.size != length:
            raise self.fail(key, f"expected {length} entries, got {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "contains NaN or infinity")
        return arr


def _is_number(x: Any) -> bool:
    """A real number (int or float, numpy scalars too), not a bool."""
    return (isinstance(x, (int, float, np.integer, np.floating))
            and not isinstance(x, (bool, np.bool_)))


def _plain(obj: Any) -> Any:
    """A numpy array as nested lists (a small one: callers check sizes after this)."""
    if isinstance(obj, np.ndarray) and obj.size <= (1 << 20):
        return obj.tolist()
    return obj


def _kind(obj: Any) -> str:
    """Name what a value is, briefly (for messages)."""
    if obj is None:
        return "null"
    if isinstance(obj, str):
        return f"the string {_short(obj)}"
    return {"dict": "a mapping", "list": "a list", "bool": f"the boolean {obj}"}.get(
        type(obj).__name__, f"a {type(obj).__name__}")


def _short(obj: Any, width: int = 60) -> str:
    """Show a value on one line (its repr), cut to ``width`` characters (inputs can be huge)."""
    if isinstance(obj, (np.floating, np.integer)):
        obj = obj.item()
    if isinstance(obj, int) and not isinstance(obj, bool) and abs(obj) > 10 ** 30:
        return f"an integer of about {int(obj.bit_length() * 0.30103) + 1} digits"
    text = " ".join(repr(obj).split()) if not isinstance(obj, (list, dict)) else \
        f"{_kind(obj)} of {len(obj)} entries"
    return text if len(text) <= width else text[:width - 3] + "..."


def _fmt_list(values) -> str:
    """[a, b] with plain numbers (no numpy reprs such as np.float64(1.0))."""
    return "[" + ", ".join(f"{float(x):g}" for x in values) + "]"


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
    source, lim = v.source, v.limits
    data = v.mapping(data, "", _TOP_KEYS, {"name", "followers", "communication", "gamma",
                                           "cost", "initial_states"})
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise v.fail("name", "expected a non-empty string")
    if len(name) > 1000:
        raise v.fail("name", f"a name of {len(name)} characters (at most 1000)")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise v.fail("description", f"expected a string, got {_kind(description)}")
    N = v.integer(data["followers"], "followers", lo=1)
    if N > lim.max_followers:
        raise v.over("followers", "N =", N, "max_followers")
    # cheap structural checks of everything of size N first, before any work grows with N
    x0_raw = data["initial_states"]
    if not isinstance(x0_raw, list) or len(x0_raw) != N + 1:
        got = len(x0_raw) if isinstance(x0_raw, list) else _kind(x0_raw)
        raise v.fail("initial_states", f"expected N+1 = {N + 1} states (leader first), got {got}")
    raw = copy.deepcopy(data)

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
    A_list = _plain(model_raw["A"])
    if not isinstance(A_list, list) or not A_list:
        raise v.fail("model.A", "expected a non-empty list of coefficient matrices "
                                "(A(rho) = sum_k rho^k A[k])")
    if isinstance(A_list[0], list) and A_list[0] and not isinstance(A_list[0][0], list):
        A_list = [A_list]  # a single constant matrix (rows of numbers), not a list of them
    if len(A_list) > lim.max_terms:
        raise v.over("model.A", "a polynomial of", len(A_list), "max_terms")
    A_coeffs = [v.matrix(Ak, f"model.A[{k}]", (n, n)) for k, Ak in enumerate(A_list)]

    # ---- coupling graph G^phi
    if coupling_raw is None:
        coup = v.mapping(data.get("coupling", {"edges": []}), "coupling", {"edges"}, {"edges"})
        coupling_raw = coup["edges"]
        if not isinstance(coupling_raw, list):
            raise v.fail("coupling.edges", "expected a list of {from, to, C} mappings")
        if len(coupling_raw) > lim.max_edges:
            raise v.over("coupling.edges", "a list of", len(coupling_raw), "max_edges")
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

    # ---- communication graph G^c among followers, and pinning
    comm = v.mapping(data["communication"], "communication", {"edges", "pinned"},
                     {"edges", "pinned"})
    comm_edges: list[tuple[int, int]] = []
    comm_seen: set[tuple[int, int]] = set()
    if not isinstance(comm["edges"], list):
        raise v.fail("communication.edges", "expected a list of [from, to] pairs")
    if len(comm["edges"]) > lim.max_edges:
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
    if len(comm["pinned"]) > lim.max_edges:
        raise v.over("communication.pinned", "a list of", len(comm["pinned"]), "max_edges")
    pinned = sorted({v.integer(x, "communication.pinned", 1, N) for x in comm["pinned"]})

    # ---- Gamma and rho(t)
    gam = v.vector(data["gamma"], "gamma", 2)
    if not gam[0] < gam[1]:
        raise v.fail("gamma", f"expected [rho_min, rho_max] with rho_min < rho_max, "
                              f"got {_fmt_list(gam)}")
    gamma = (float(gam[0]), float(gam[1]))
    rho_raw = data.get("rho", {"type": "constant", "value": float(np.mean(gamma))})
    rho = _rho_signal(rho_raw, v)

    # ---- uncertainty Delta(t)
    unc = v.mapping(data.get("uncertainty", {}), "uncertainty",
                    {"class", "model", "value", "hold", "seed", "per"}, set())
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

    # ---- initial states (their count was checked first)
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
        description=description, source=source, raw=raw,
    )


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


def _design(obj: Any, gamma: tuple[float, float], v: _V) -> dict:
    v.mapping(obj, "design", {"points", "count", "beta", "corner_fraction", "corners",
                              "rate_condition", "max_points", "objective", "margin", "q",
                              "switching", "table_tol", "backend"}, set())
    points = obj.get("points")
    if points == "auto":
        pass  # searched by the design (lpv_core.pointsearch), up to max_points
    elif points is not None:
        pts = v.vector(points, "design.points", limit="design")
        if pts.size < 1 or np.any(np.diff(pts) <= 0):
            raise v.fail("design.points", "expected strictly increasing design points")
        for r in pts:
            if not gamma[0] <= r <= gamma[1]:
                raise v.fail("design.points", f"design point {r:g} outside Gamma "
                                              f"[{gamma[0]:g}, {gamma[1]:g}]")
        points = pts.tolist()
    count = v.integer(obj.get("count", 4), "design.count", lo=1, hi=MAX_DESIGN_POINTS)
    beta = obj.get("beta", "auto")
    if beta != "auto":
        b = v.vector(beta if isinstance(beta, list) else [beta], "design.beta", limit="design")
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
    max_points = v.integer(obj.get("max_points", 8), "design.max_points", lo=1,
                           hi=MAX_DESIGN_POINTS)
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
    horizon = v.number(obj.get("horizon", 12.0), "simulation.horizon", positive=True)
    period = v.number(obj.get("period", 0.005), "simulation.period", positive=True)
    if horizon / period > v.limits.max_steps:
        raise v.over("simulation", "horizon / period =", math.ceil(horizon / period),
                     "max_steps")
    return {
        "horizon": horizon,
        "period": period,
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


def load_scenario(spec: str | Path, limits: Limits | None = None) -> Scenario:
    """Load a scenario from a YAML file path or a built-in name such as ``paper_example``.

    Parameters
    ----------
    spec : str or Path
        A YAML file, or the name of a built-in scenario.
    limits : Limits, optional
        Size limits (default :data:`lpv_core.limits.DEFAULT_LIMITS`): the file size is
        checked before the file is read, the rest before the work that grows with them.

    Raises
    ------
    ScenarioError
        If the file is missing, unreadable, too large, not UTF-8, not valid YAML, uses a
        YAML alias, or fails validation; always one line naming the file.
    """
    limits = limits or DEFAULT_LIMITS
    spec = str(spec)
    path = Path(spec)
    if not path.is_file() and not spec.endswith((".yaml", ".yml")) and "/" not in spec:
        res = _SCENARIO_DIR / f"{spec}.yaml"
        if not res.is_file():
            raise ScenarioError(spec, "scenario", "no such file and no built-in "
                                f"scenario of that name (built-in: "
                                f"{', '.join(builtin_scenarios())})")
        path = res
    elif not path.is_file():
        raise ScenarioError(spec, "scenario", "file not found")
    source = spec
    text = _read_text(path, source, limits.max_file_bytes)
    try:
        data = yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 - a SafeLoader subclass
    except _AliasRefused as exc:
        raise ScenarioError(source, f"line {exc.problem_mark.line + 1}",
                            "YAML aliases (*name) are not allowed in a scenario: write the "
                            "value out") from None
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


def _read_text(path: Path, source: str, max_bytes: int) -> str:
    """The file's text: its size checked before reading, UTF-8 decoded, one-line errors."""
    def too_large(size: int | str) -> ScenarioError:
        return ScenarioError(source, "scenario", f"file of {size} bytes exceeds the limit "
                             f"max_file_bytes = {max_bytes} (allow more with --limit "
                             "max_file_bytes=N)")

    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise too_large(size)
        with path.open("rb") as fh:
            data = fh.read(max_bytes + 1)  # the file may grow between stat and read
    except OSError as exc:
        raise ScenarioError(source, "scenario", f"cannot read the file "
                            f"({exc.strerror or type(exc).__name__})") from None
    if len(data) > max_bytes:
        raise too_large(f"more than {max_bytes}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, "scenario", f"not UTF-8 text (byte 0x{data[exc.start]:02x} "
                            f"at offset {exc.start}): a scenario is a YAML text file") from None


class _AliasRefused(yaml.composer.ComposerError):
    """A YAML alias in a scenario (refused: aliases expand a small file into a huge one)."""


class _NoAliasLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader that refuses aliases (``*name``) while composing.

    Anchors alone are harmless; an alias is how a few hundred bytes become gigabytes
    ("billion laughs"), and a scenario never needs one.
    """

    def compose_node(self, parent, index):  # noqa: D102 - PyYAML's Composer API
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise _AliasRefused(None, None, f"alias *{event.anchor}", event.start_mark)
        return super().compose_node(parent, index)
