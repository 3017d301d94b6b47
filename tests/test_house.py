"""The house stays in rooms of a size one can read: no module of the node and library
packages over 400 lines, no class over 250; every node declares from one Param table and
every managed node is a ManagedNode (issue 32)."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The packages the limits hold for (the launcher, the core and the analysis are apart).
PACKAGES = ("plant_sim", "agent_node", "gain_server", "lpv_ros", "lpv_bag", "lpv_recorder")
MAX_FILE_LINES = 400
MAX_CLASS_LINES = 250


def _sources(pkg: str) -> list[Path]:
    return sorted(p for p in (ROOT / pkg / pkg).rglob("*.py") if "__pycache__" not in p.parts)


def oversized(path: Path) -> list[str]:
    """What in ``path`` is over the limits, in words ('' for nothing)."""
    text = path.read_text(encoding="utf-8")
    out = []
    lines = len(text.splitlines())
    if lines > MAX_FILE_LINES:
        out.append(f"{path.relative_to(ROOT)}: {lines} lines (> {MAX_FILE_LINES})")
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ClassDef):
            size = node.end_lineno - node.lineno + 1
            if size > MAX_CLASS_LINES:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}: class {node.name} "
                           f"{size} lines (> {MAX_CLASS_LINES})")
    return out


def test_no_module_or_class_over_the_limits() -> None:
    problems = [p for pkg in PACKAGES for f in _sources(pkg) for p in oversized(f)]
    assert not problems, "split along a seam:\n" + "\n".join(problems)


def test_the_size_check_sees_an_oversized_file_and_class(tmp_path) -> None:
    big = ROOT / "tests" / f".house_probe_{tmp_path.name}.py"
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_CLASS_LINES))
    big.write_text("class Big:\n" + body + "\n" + "\n" * MAX_FILE_LINES)
    try:
        found = oversized(big)
    finally:
        big.unlink()
    assert len(found) == 2 and "class Big 251 lines" in found[1]


NODES = [("plant_sim.plant_sim_node", "PlantSim", True),
         ("gain_server.gain_server_node", "GainServer", True),
         ("agent_node.agent_node", "AgentNode", True),
         ("lpv_recorder.recorder", "BagRecorder", False),
         ("lpv_live.live_view_node", "LiveView", False)]


@pytest.mark.parametrize(("module", "cls", "managed"), NODES)
def test_every_node_declares_from_one_table(module: str, cls: str, managed: bool) -> None:
    pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
    from lpv_ros.node_base import AUTOSTART, ManagedNode
    from lpv_ros.params import Param

    mod = importlib.import_module(module)
    assert hasattr(mod, cls)
    table = mod.PARAMETERS
    assert table and all(isinstance(p, Param) for p in table)
    assert len({p.name for p in table}) == len(table)
    if managed:
        assert table[-1] is AUTOSTART and issubclass(getattr(mod, cls), ManagedNode)
