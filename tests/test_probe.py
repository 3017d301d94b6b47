# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Every input is checked before the first solve or the first node (issue 29).

A probe found bad inputs refused only after the work they spoil: ``lpv synth --key
/dev/zero`` solved the whole design first, ``--out`` naming a file was an unexpected
FileExistsError, ``lpv run --period 30 --horizon 1`` synthesized before saying no, and
``--agents-per-process 1000`` ran.  Each bad input here runs as the user would type it
(a subprocess of ``python -m lpv_core.cli``, HOME, TMPDIR and the working folder each an
empty folder of their own) and must give one line of error with exit code 2, no progress
line, no output at all (no OUT, no schedule.json, nothing in HOME, TMPDIR or the working
folder, the input files unchanged) and no process left behind.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lpv_core.cli import build_parser

#: Verbs that cannot run here (the core without the ROS workspace), by name.
UNAVAILABLE = build_parser().get_default("unavailable_verbs")

#: (argv template, what the one line must say).  {out} is a fresh output folder,
#: {file} a regular file, {dir} a folder, {short} a 5-byte key, {missing} a path in a
#: folder that does not exist.
CASES = {
    # key files: refused before the solve, nothing created
    "key /dev/zero": (["synth", "paper_example", "--key", "/dev/zero", "--out", "{out}"],
                      "not a regular file"),
    "key a folder": (["synth", "paper_example", "--key", "{dir}", "--out", "{out}"],
                     "not a regular file"),
    "key too short": (["synth", "paper_example", "--key", "{short}", "--out", "{out}"],
                      "shorter than 16"),
    "key in no folder": (["synth", "paper_example", "--key", "{missing}", "--out", "{out}"],
                         "does not exist"),
    "run key /dev/zero": (["run", "paper_example", "--key", "/dev/zero", "--out", "{out}"],
                          "not a regular file"),
    "run key too short": (["run", "paper_example", "--key", "{short}", "--out", "{out}"],
                          "shorter than 16"),
    "run key in no folder": (["run", "paper_example", "--key", "{missing}", "--out", "{out}"],
                             "does not exist"),
    # --out a file, or under one, for every verb that has --out
    **{f"{verb} out a file": ([verb, *pos, "--out", "{file}"], "exists and is not a folder")
       for verb, pos in (("synth", ["paper_example"]), ("simulate", ["paper_example"]),
                         ("montecarlo", ["paper_example"]), ("max-period", ["paper_example"]),
                         ("run", ["paper_example"]), ("analyze", ["{dir}"]))},
    **{f"{verb} out under a file": ([verb, *pos, "--out", "{file}/sub"], "is not a folder")
       for verb, pos in (("synth", ["paper_example"]), ("simulate", ["paper_example"]),
                         ("run", ["paper_example"]), ("analyze", ["{dir}"]))},
    # the run's options, against each other and the scenario
    "period above horizon": (["run", "paper_example", "--period", "30", "--horizon", "1",
                              "--out", "{out}"], "shorter than one period"),
    "period above the scenario's horizon": (["run", "paper_example", "--period", "30",
                                             "--out", "{out}"], "horizon from the scenario"),
    "period below the floor": (["run", "paper_example", "--period", "1e-9", "--out", "{out}"],
                               "below the shortest period"),
    "period 0": (["run", "paper_example", "--period", "0", "--out", "{out}"], "--period"),
    "horizon of too many steps": (["run", "paper_example", "--horizon", "1e6",
                                   "--out", "{out}"], "max_steps"),
    "horizon 0": (["run", "paper_example", "--horizon", "0", "--out", "{out}"], "--horizon"),
    "horizon nan": (["run", "paper_example", "--horizon", "nan", "--out", "{out}"],
                    "--horizon"),
    "agents per process 0": (["run", "paper_example", "--agents-per-process", "0",
                              "--out", "{out}"], "--agents-per-process"),
    "agents per process above N": (["run", "paper_example", "--agents-per-process", "1000",
                                    "--out", "{out}"], "1..20"),
    # scenario and limits
    "unknown scenario": (["synth", "no_such_scenario", "--out", "{out}"],
                         "no built-in scenario"),
    "run unknown scenario": (["run", "no_such_scenario", "--out", "{out}"],
                             "no built-in scenario"),
    "limit without =": (["synth", "paper_example", "--limit", "foo", "--out", "{out}"],
                        "NAME=VALUE"),
    "limit not a number": (["synth", "paper_example", "--limit", "max_followers=abc",
                            "--out", "{out}"], "max_followers"),
    "limit unknown": (["synth", "paper_example", "--limit", "no_such_limit=3",
                       "--out", "{out}"], "no_such_limit"),
}


def _session_members(sid: int) -> list[int]:
    """Processes of the session ``sid`` still alive (the probe's and its children)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # gone meanwhile
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # state, ppid, pgrp, session, ...
        if int(fields[3]) == sid:
            found.append(int(entry.name))
    return found


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every path under ``folder`` with its bytes (None: a folder)."""
    return {str(p.relative_to(folder)): None if p.is_dir() else p.read_bytes()
            for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_input_is_refused_before_any_work(tmp_path, case):
    argv, says = CASES[case]
    if argv[0] in UNAVAILABLE:
        pytest.skip(f"`lpv {argv[0]}` is not available here (the core without ROS)")
    home, cwd, tmp, inputs = (tmp_path / d for d in ("home", "cwd", "tmp", "inputs"))
    for d in (home, cwd, tmp, inputs / "folder"):
        d.mkdir(parents=True)
    (inputs / "file").write_text("not a folder\n")
    (inputs / "short.key").write_bytes(b"12345")
    out = tmp_path / "out"
    names = {"out": out, "file": inputs / "file", "dir": inputs / "folder",
             "short": inputs / "short.key", "missing": inputs / "no_such_folder" / "key"}
    args = [a.format(**names) for a in argv]
    before = _tree(inputs)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("XDG_", "MPL", "ROS_HOME", "ROS_LOG"))}
    env.update(HOME=str(home), TMPDIR=str(tmp), ROS_DOMAIN_ID="0")
    proc = subprocess.Popen([sys.executable, "-m", "lpv_core.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=120)  # a hang guard only
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    lines = stderr.strip().splitlines()
    assert proc.returncode == 2, (case, stdout, stderr)
    assert len(lines) == 1 and "error:" in lines[0] and says in lines[0], (case, lines)
    assert "Traceback" not in stderr and "unexpected" not in stderr
    assert stdout == ""  # no progress, no result line: nothing was solved
    assert not out.exists()  # refused before OUT was made
    assert not list(tmp_path.rglob("schedule.json"))
    for d in (home, cwd, tmp):
        assert not any(d.iterdir()), (case, d.name, list(d.iterdir()))
    assert _tree(inputs) == before  # no key written, the file under --out untouched
    assert _session_members(proc.pid) == []  # no process left behind


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_an_output_folder_that_cannot_be_made_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    r = subprocess.run([sys.executable, "-m", "lpv_core.cli", "synth", "paper_example",
                        "--out", str(locked / "out")], capture_output=True, text=True,
                       timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "not writable" in lines[0], lines
    assert not (locked / "out").exists()


def test_the_checks_are_the_api_s_too(tmp_path):
    """run_network(...) and RunOptions refuse the same inputs as `lpv run` (no ROS needed)."""
    options = pytest.importorskip("lpv_bringup.options",
                                  reason="lpv_bringup is not installed (tools/setup.sh)")
    from lpv_core.errors import LPVError

    (tmp_path / "file").write_text("x")
    for kw, says in ((dict(period=1e-9), "below the shortest period"),
                     (dict(period=30.0), "shorter than one period"),
                     (dict(horizon=float("nan")), "--horizon"),
                     (dict(agents_per_process=21), "1..20"),
                     (dict(out=tmp_path / "file"), "not a folder"),
                     (dict(key_file="/dev/zero"), "not a regular file"),
                     (dict(domain_id=500), "--domain-id")):
        with pytest.raises((LPVError, options.RunError), match=says):
            options.RunOptions("paper_example", **{"out": tmp_path / "o", **kw})
    assert options.RunOptions("paper_example", out=tmp_path / "o").validate() == 2400
    assert not (tmp_path / "o").exists()
