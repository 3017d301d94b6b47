# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Every option of every verb is checked while the line is parsed: one line, exit 2.

Issue: ``lpv run --period 0`` ran at 5 ms, ``--horizon 1e12`` was a plant traceback,
``--period nan`` an unexpected ValueError, ``--domain-id 500`` let the recorder exit,
``--hosts 1`` was an unexpected NetnsError.  A property test feeds every typed option of
every verb random text and numbers: the parser either refuses it in one line with exit 2
or yields a finite value within the option's range.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lpv_core.argtypes import check_steps
from lpv_core.cli import build_parser
from lpv_core.errors import LPVError

POSITIONALS = {"synth": ["paper_example"], "simulate": ["paper_example"],
               "montecarlo": ["paper_example"], "max-period": ["paper_example"],
               "sampling": ["paper_example"], "run": ["paper_example"], "analyze": ["bag"],
               "repair": ["bag"], "record": [], "scenarios": []}

#: Ranges the issue names (and a few more), checked beyond "finite".
RANGES = {("run", "--period"): (0.0, 60.0, True), ("run", "--horizon"): (0.0, 1e7, True),
          ("run", "--timeout"): (0.0, 3600.0, True), ("run", "--domain-id"): (0, 232, False),
          ("run", "--link-delay"): (0.0, 1e4, False), ("run", "--link-loss"): (0.0, 100.0, False),
          ("montecarlo", "--draws"): (1, 100_000, False)}


def _typed_options() -> list[tuple[str, str]]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for verb, sp in sub.choices.items():
        for action in sp._actions:
            if action.option_strings and action.type is not None:
                out.append((verb, action.option_strings[-1]))
    return sorted(set(out))


OPTIONS = _typed_options()
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10**15, max_value=10**15).map(str),
    st.sampled_from(["nan", "inf", "-inf", "-0", "0", "1e12", "-5", "abc", "", "1:2", "3:",
                     ":4", "1e-320", "0x10", "auto", "5:0"]),
    st.text(max_size=12))


def test_every_verb_has_its_typed_options_checked():
    verbs = {v for v, _ in OPTIONS}
    assert {"run", "synth", "montecarlo", "max-period", "analyze"} <= verbs, verbs
    assert ("run", "--period") in OPTIONS and ("run", "--link-cut") in OPTIONS


@settings(max_examples=400, deadline=None)
@given(option=st.sampled_from(OPTIONS), value=VALUES)
def test_a_value_is_refused_in_one_line_or_in_range(option, value):
    verb, opt = option
    parser = build_parser()
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            args = parser.parse_args([verb, *POSITIONALS.get(verb, []), f"{opt}={value}"])
    except SystemExit as exc:
        lines = err.getvalue().strip().splitlines()
        assert exc.code == 2 and len(lines) == 1 and opt in lines[0], lines
        return
    dest = next(a.dest for a in parser._subparsers._group_actions[0].choices[verb]._actions
                if opt in a.option_strings)
    got = getattr(args, dest)
    if isinstance(got, float):
        assert math.isfinite(got)
    if (verb, opt) in RANGES:
        lo, hi, lo_open = RANGES[(verb, opt)]
        assert (got > lo if lo_open else got >= lo) and got <= hi, (verb, opt, value, got)


@pytest.mark.parametrize("argv", [
    ["--period", "0"], ["--period", "-0.005"], ["--period", "nan"], ["--horizon", "1e12"],
    ["--horizon", "-5"], ["--horizon", "nan"], ["--timeout", "0"], ["--domain-id", "-1"],
    ["--domain-id", "500"], ["--link-cut", "abc"], ["--link-delay", "-5"],
    ["--agents-per-process", "-1"], ["--hosts", "1"], ["--hosts", "300"],
    ["--rt-priority", "100"]])
def test_the_values_the_issue_found_are_refused(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["run", "paper_example", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and argv[0] in err[0], err


def test_steps_beyond_the_limit_are_refused_before_anything_starts():
    assert check_steps(12.0, 0.005) == 2400
    for horizon, period in [(1e7, 0.005), (0.001, 0.005)]:
        with pytest.raises(LPVError):
            check_steps(horizon, period)
