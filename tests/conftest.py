"""Shared fixtures for the lpv_core tests.

The package is imported as ``lpv_core`` straight from the source tree: the folder
``<repo>/lpv_core`` (which holds the ``lpv_core`` package) goes first on sys.path, so the
tests run without installing anything.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

_PKG_ROOT = Path(__file__).parents[1] / "lpv_core"
if str(_PKG_ROOT) not in sys.path:
    sys.path.insert(0, str(_PKG_ROOT))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

# The built packages before their `<pkg>/test` folders are collected: pytest puts the
# checkout on sys.path, where each top-level folder would shadow its package as an empty
# namespace (and `plant_sim.plant_loop` would not be found).
for _name in ("lpv_bag", "lpv_analysis", "lpv_ros", "lpv_recorder", "gain_server", "agent_node",
              "plant_sim", "lpv_bringup", "lpv_live"):
    try:
        importlib.import_module(_name)
    except ImportError:  # the core without ROS, or a package not built
        pass

PAPER_YAML = _PKG_ROOT / "lpv_core" / "scenarios" / "paper_example.yaml"


def generic_scenario_dict(N: int = 3, n: int = 2, comm_edges=None, pinned=None,
                          coupling=None, A=None, B1=None, B2=None, Q=None, R=None) -> dict:
    """A small valid scenario mapping in the generic (``model``) form.

    Defaults: the chain 1 -> 2 -> ... -> N pinned at its head, no coupling, a stable
    constant A, Q = I, R = 1.  Every argument overrides one part.
    """
    if comm_edges is None:
        comm_edges = [[k, k + 1] for k in range(1, N)]
    if pinned is None:
        pinned = [1]
    if A is None:
        A = [(-np.eye(n)).tolist()]
    if B1 is None:
        B1 = np.ones((n, 1)).tolist()
    if B2 is None:
        B2 = np.ones((n, 1)).tolist()
    return {
        "name": "generic_test",
        "followers": N,
        "model": {"A": A, "B1": B1, "B2": B2},
        "coupling": {"edges": list(coupling or [])},
        "communication": {"edges": [list(e) for e in comm_edges], "pinned": list(pinned)},
        "gamma": [-1.0, 1.0],
        "cost": {"Q": (np.eye(n) if Q is None else np.asarray(Q)).tolist(),
                 "R": [[1.0]] if R is None else R},
        "initial_states": [[float(k + 1)] * n for k in range(N + 1)],
    }


def topology_reference(N: int, comm_edges, pinned) -> tuple[np.ndarray, np.ndarray, float, float]:
    """L0^c + G, vartheta, sigma, lambda_hat straight from Section 2.1 / eq. (sigma.lambdahat).

    Written from the definitions, independently of ``lpv_core.graphs``: a_ij = 1 iff the
    edge (j, i) exists, L0^c = P - A0^c with P the in-degrees, vartheta = (L0^c + G)^-1 1,
    sigma = lambda_min(Theta^-1 L + L' Theta^-1) / 2 and
    lambda_hat = lambda_max(L' Theta^-2 L) = ||Theta^-1 L||_2^2.
    """
    L = np.zeros((N, N))
    for j, i in comm_edges:
        L[i - 1, i - 1] += 1.0
        L[i - 1, j - 1] -= 1.0
    for i in pinned:
        L[i - 1, i - 1] += 1.0
    vartheta = np.linalg.solve(L, np.ones(N))
    Ti = np.diag(1.0 / vartheta)
    sigma = 0.5 * float(np.linalg.eigvalsh(Ti @ L + L.T @ Ti).min())
    lambda_hat = float(np.linalg.norm(Ti @ L, 2) ** 2)
    return L, vartheta, sigma, lambda_hat


@pytest.fixture
def make_dict():
    """Factory for small valid generic scenario mappings (see :func:`generic_scenario_dict`)."""
    return generic_scenario_dict


@pytest.fixture
def topo_ref():
    """Reference vartheta, sigma, lambda_hat from the definitions (:func:`topology_reference`)."""
    return topology_reference


@pytest.fixture(scope="session")
def paper_yaml() -> Path:
    """Path of the shipped paper example."""
    return PAPER_YAML


@pytest.fixture(scope="session")
def paper_scenario():
    """The paper example (Section 4), loaded by name."""
    from lpv_core.scenario import load_scenario

    return load_scenario("paper_example")


def small_schedule_dict(N: int = 3, n: int = 2, p: int = 1) -> dict:
    """A valid sealed schedule mapping with constant gains (no synthesis needed)."""
    import copy

    from lpv_core.integrity import seal_schedule

    agents = []
    for i in range(1, N + 1):
        table = {"rho_grid": [-1.0, 0.0, 1.0], "gains": [0.5] * (3 * n * p)}
        agents.append({"id": i, "neighbors": [i - 1] if i > 1 else [], "pinned": i == 1,
                       "vartheta": float(i), "interpolated": dict(table),
                       "switching": copy.deepcopy(table)})
    return seal_schedule({
        "schema": 1, "scenario": "small", "scenario_hash": "0" * 64, "n": n, "p": p, "N": N,
        "gamma": [-1.0, 1.0], "design_points": [-1.0, 1.0], "corner_points": [-0.1, 0.1],
        "switch_points": [0.0], "rho_dot_max": 1.0, "performance_bound": 10.0,
        "table_rel_error": 0.0, "sigma": 0.5, "lambda_hat": 1.0, "agents": agents})


@pytest.fixture
def small_schedule():
    """Factory of small valid sealed schedule mappings (:func:`small_schedule_dict`)."""
    return small_schedule_dict


def nodes_built(pkgs: tuple[str, ...] = ("gain_server", "agent_node", "plant_sim")) -> bool:
    """True if every package's executable is on AMENT_PREFIX_PATH (`ros2 run` finds it)."""
    import os

    def have(pkg: str) -> bool:
        return any(prefix and Path(prefix, "lib", pkg, pkg).is_file()
                   for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep))

    return all(have(p) for p in pkgs)


def pytest_configure(config) -> None:
    """Register the ``nodes`` marker: a test that starts node processes."""
    config.addinivalue_line("markers", "nodes: needs the built node executables (ros2 run)")


def pytest_collection_modifyitems(config, items) -> None:
    """Skip the ``nodes`` tests, with the reason, where the workspace is not built."""
    if nodes_built():
        return
    skip = pytest.mark.skip(reason="node executables not built: bash tools/setup.sh && "
                                   "source tools/ros_env.sh")
    for item in items:
        if "nodes" in item.keywords:
            item.add_marker(skip)


def _gain_server_output(cmd: list[str], env: dict, cwd=None, within: float = 120.0,
                        stop_within: float = 10.0) -> str:
    """Run a gain server until it published (or logged an error), SIGINT it; its output.

    Reads its output line by line until ``published the gain schedule`` or ``[ERROR]``
    (at most ``within`` s: a bound a loaded host meets), then stops it.
    """
    import signal
    import subprocess
    import time

    p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    out = ""
    try:
        deadline = time.monotonic() + within
        while time.monotonic() < deadline and "published the gain schedule" not in out \
                and "[ERROR]" not in out:
            line = p.stdout.readline()
            if not line:
                break
            out += line
    finally:
        p.send_signal(signal.SIGINT)
        out += p.communicate(timeout=stop_within)[0]
    return out


@pytest.fixture
def gain_server_output():
    """:func:`_gain_server_output`: a gain server run until it published, then stopped."""
    return _gain_server_output
