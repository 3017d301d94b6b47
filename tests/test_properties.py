"""Property-based tests (hypothesis): no input crashes the loaders or the per-step decode.

- Random scenario structures (mutations of the paper example and of a generic scenario:
  any JSON/YAML value put anywhere, keys dropped or added) either load or raise
  :class:`ScenarioError` with one line naming the source, never another exception (no
  time bound: input size limits are tested by what cannot grow, tests/test_limits.py).
- Random text and bytes as scenario and schedule files: a one-line :class:`LPVError`.
- Random mutations of a valid sealed schedule: a :class:`Schedule` or one LPVError line.
- The fixed-layout CDR decoders of the per-step messages raise only :class:`CdrError` on
  any bytes, and decode every well-typed message the encoders write back to its values.

``max_examples`` is kept modest so the whole module runs in a few seconds.
"""

from __future__ import annotations

import copy
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lpv_core.errors import LPVError, ScenarioError
from lpv_core.gains import Schedule, load_schedule
from lpv_core.scenario import Scenario, load_scenario, scenario_from_dict
from lpv_ros.cdr import (
    RHO_SIZE,
    CdrError,
    ControlDecoder,
    ControlEncoder,
    RhoEncoder,
    StateDecoder,
    StateEncoder,
    control_size,
    decode_rho,
    state_size,
)

PROPS = settings(max_examples=120, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.function_scoped_fixture,
                                        HealthCheck.too_slow])
FAST_PROPS = settings(max_examples=300, deadline=None, derandomize=True)

PAPER = yaml.safe_load((Path(__file__).resolve().parents[1] / "lpv_core" / "lpv_core" /
                        "scenarios" / "paper_example.yaml").read_text())

# any value a YAML or JSON document can hold, small
leaves = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(10 ** 30), max_value=10 ** 30),
    st.sampled_from([0, 1, -1, 2, 21, 10 ** 400, 2 ** 63]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8), st.sampled_from(["auto", "ring", "chain", "cos", "table", "nominal"]))
values = st.recursive(leaves, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=12)


def _paths(obj, prefix=()):
    """Every path (tuple of keys/indices) into a nested dict/list, the root excluded."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append(prefix + (k,))
            out.extend(_paths(v, prefix + (k,)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:6]):  # the first entries of long lists are enough
            out.append(prefix + (i,))
            out.extend(_paths(v, prefix + (i,)))
    return out


PAPER_PATHS = _paths(PAPER)


@st.composite
def mutated(draw, base, paths):
    """A copy of ``base`` with 1-3 random edits: a value replaced, a key dropped or added."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            action = draw(st.sampled_from(["replace", "replace", "drop", "add"]))
            if action == "replace":
                parent[path[-1]] = draw(values)
            elif action == "drop" and isinstance(parent, dict):
                parent.pop(path[-1], None)
            elif action == "drop":
                del parent[path[-1]]
            elif isinstance(parent, dict):
                parent[draw(st.text(max_size=6))] = draw(values)
            elif isinstance(parent, list):
                parent.append(draw(values))
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit removed or replaced this path: skip the edit
    return doc


def _result_or_one_line(fn, source, error=ScenarioError, kind=Scenario):
    """fn()'s result (a ``kind``), or None after an ``error`` of one line naming ``source``."""
    try:
        result = fn()
    except error as exc:
        msg = str(exc)
        assert "\n" not in msg, msg
        assert msg.startswith(f"{source}: "), msg
        return None
    assert isinstance(result, kind)
    return result


def _loads_or_one_line(fn, source):
    return _result_or_one_line(fn, source)


@PROPS
@given(mutated(PAPER, PAPER_PATHS))
def test_random_paper_structures_load_or_fail_in_one_line(doc):
    _loads_or_one_line(lambda: scenario_from_dict(doc, "p.yaml"), "p.yaml")


@PROPS
@given(st.data())
def test_random_generic_structures_load_or_fail_in_one_line(make_dict, data):
    base = make_dict(N=3)
    doc = data.draw(mutated(base, _paths(base)))
    _loads_or_one_line(lambda: scenario_from_dict(doc, "g.yaml"), "g.yaml")


@PROPS
@given(values)
def test_any_document_loads_or_fails_in_one_line(doc):
    _loads_or_one_line(lambda: scenario_from_dict(doc, "any.yaml"), "any.yaml")


@PROPS
@given(st.one_of(st.text(max_size=200),
                 st.builds(lambda doc: yaml.safe_dump(doc), mutated(PAPER, PAPER_PATHS))))
def test_random_yaml_text_files(tmp_path_factory, text):
    f = tmp_path_factory.mktemp("yaml") / "s.yaml"
    f.write_text(text, encoding="utf-8", errors="surrogatepass")
    _loads_or_one_line(lambda: load_scenario(f), str(f))


@PROPS
@given(st.binary(max_size=300))
def test_random_bytes_as_a_scenario_file(tmp_path_factory, data):
    f = tmp_path_factory.mktemp("bin") / "s.yaml"
    f.write_bytes(data)
    _loads_or_one_line(lambda: load_scenario(f), str(f))


# ----------------------------------------------------------------------------- schedules

def _mutated_schedule_file(tmp_path_factory, small_schedule, data):
    """A small valid schedule with random edits, written to a fresh schedule.json."""
    base = small_schedule()
    f = tmp_path_factory.mktemp("sched") / "schedule.json"
    f.write_text(json.dumps(data.draw(mutated(base, _paths(base)))))
    return f


def _schedule_or_one_line(path):
    return _result_or_one_line(lambda: load_schedule(path), path, LPVError, Schedule)


@PROPS
@given(st.data())
def test_random_schedule_structures(tmp_path_factory, small_schedule, data):
    f = _mutated_schedule_file(tmp_path_factory, small_schedule, data)
    _schedule_or_one_line(f)


@PROPS
@given(st.data())
def test_random_schedule_structures_unsealed(tmp_path_factory, small_schedule, data):
    """Skip the digest check: the type checks alone must hold every structure."""
    f = _mutated_schedule_file(tmp_path_factory, small_schedule, data)
    try:
        load_schedule(f, verify=False)
    except LPVError as exc:
        assert "\n" not in str(exc)


@PROPS
@given(st.binary(max_size=300), st.integers(0, 10 ** 6))
def test_random_and_truncated_bytes_as_a_schedule_file(tmp_path_factory, small_schedule, data,
                                                      cut):
    f = tmp_path_factory.mktemp("sbin") / "schedule.json"
    f.write_bytes(data)
    assert _schedule_or_one_line(f) is None
    text = json.dumps(small_schedule()).encode()
    f.write_bytes(text[:cut % len(text)])  # a file cut short
    assert _schedule_or_one_line(f) is None


# ----------------------------------------------------------------------------- CDR decode

def _only_cdr_error(fn, *args):
    try:
        return fn(*args)
    except CdrError as exc:
        assert "\n" not in str(exc)
        return None


headers = st.sampled_from([b"\x00\x01\x00\x00", b"\x00\x00\x00\x00", b"\x00\x01\xff\xff",
                           b"\x01\x00\x00\x00"])


@st.composite
def near_messages(draw):
    """Bytes around the valid sizes: a plausible header and the right length, or almost."""
    n = draw(st.integers(0, 6))
    size = draw(st.sampled_from([state_size(n), control_size(n), RHO_SIZE]))
    size = max(0, size + draw(st.sampled_from([0, 0, 0, -1, 1, -8, 8])))
    head = draw(headers)
    body = draw(st.binary(min_size=max(0, size - 4), max_size=max(0, size - 4)))
    return n, (head + body)[:size]


@FAST_PROPS
@given(st.one_of(st.tuples(st.integers(0, 6), st.binary(max_size=120)), near_messages()))
def test_decoders_raise_only_cdr_error(case):
    n, data = case
    state, control = StateDecoder(n), ControlDecoder(n)
    for buf in (data, bytearray(data), memoryview(data)):
        _only_cdr_error(state.decode, buf)
        _only_cdr_error(control.decode, buf)
        _only_cdr_error(decode_rho, buf)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)
u32 = st.integers(0, 2 ** 32 - 1)
i32 = st.integers(-(2 ** 31), 2 ** 31 - 1)
u64 = st.integers(0, 2 ** 64 - 1)


def _same(a, b):
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)


@FAST_PROPS
@given(u32, st.integers(0, 8), u64, i32, u32, st.data())
def test_state_round_trip(ident, n, step, sec, nsec, data):
    x = np.array(data.draw(st.lists(finite_or_not, min_size=n, max_size=n)), dtype=float)
    buf = StateEncoder(ident, n).encode(step, sec, nsec, x)
    got = StateDecoder(n).decode(buf)
    assert got[:4] == (step, ident, sec, nsec) and _same(got[4], x)
    # the same message read with another dimension is refused, never misread
    assert _only_cdr_error(StateDecoder(n + 1).decode, buf) is None


@FAST_PROPS
@given(u32, st.integers(0, 8), u64, i32, u32, i32, u32, st.data())
def test_control_round_trip(ident, p, step, sec, nsec, ssec, snsec, data):
    u = np.array(data.draw(st.lists(finite_or_not, min_size=p, max_size=p)), dtype=float)
    buf = ControlEncoder(ident, p).encode(step, sec, nsec, u, ssec, snsec)
    got = ControlDecoder(p).decode(buf)
    assert (got[0], got[1], got[3], got[4]) == (step, ident, ssec, snsec) and _same(got[2], u)
    assert _only_cdr_error(ControlDecoder(p + 1).decode, buf) is None


@FAST_PROPS
@given(u64, i32, u32, finite_or_not, finite_or_not)
def test_rho_round_trip(step, sec, nsec, rho, rho_dot):
    got = decode_rho(RhoEncoder().encode(step, sec, nsec, rho, rho_dot))
    assert (got[0], got[3], got[4]) == (step, sec, nsec)
    assert _same(got[1:3], [rho, rho_dot])


@FAST_PROPS
@given(st.integers(0, 6), u64, st.data())
def test_big_endian_message_with_a_wrong_length_field_is_refused(n, step, data):
    length = data.draw(u32.filter(lambda v: v != n))
    head = b"\x00\x00\x00\x00" + struct.pack(">iIII", 0, 0, 1, length) + b"\x00" * (8 * n)
    with pytest.raises(CdrError, match="values"):
        StateDecoder(n).decode(head + struct.pack(">Q", step))
    with pytest.raises(CdrError, match="values"):
        ControlDecoder(n).decode(head + struct.pack(">QiI", step, 0, 0))
