# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""package.xml is well formed, format 3, complete, and declares an ament_python package."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]


def manifest_problems(path: Path) -> list[str]:
    """List what is missing or wrong in the manifest at ``path`` (empty if nothing)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        return [f"{path.name} is not well-formed XML: {exc}"]
    problems = []
    if root.tag != "package" or root.get("format") != "3":
        problems.append(f"root is <{root.tag} format={root.get('format')!r}>, "
                        "expected <package format=\"3\">")
    for tag in ("name", "version", "description", "license"):
        if not (root.findtext(tag) or "").strip():
            problems.append(f"<{tag}> is missing or empty")
    maintainer = root.find("maintainer")
    if maintainer is None or not (maintainer.text or "").strip() or not maintainer.get("email"):
        problems.append("<maintainer> with a name and an email attribute is missing")
    if not re.fullmatch(r"\d+\.\d+\.\d+", (root.findtext("version") or "").strip()):
        problems.append("<version> is not MAJOR.MINOR.PATCH")
    if (root.findtext("name") or "").strip() != path.parent.name:
        problems.append(f"<name> is not the package folder's name {path.parent.name!r}")
    if (root.findtext("export/build_type") or "").strip() != "ament_python":
        problems.append("<export><build_type> is not ament_python")
    return problems


def test_xmllint() -> None:
    """The manifest passes every check of :func:`manifest_problems`."""
    problems = manifest_problems(PACKAGE / "package.xml")
    assert not problems, "package.xml:\n" + "\n".join(problems)
