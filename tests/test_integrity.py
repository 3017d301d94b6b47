"""Integrity of schedules without ROS: hashes of what was solved, digests, signatures.

One test per defect of the integrity issue that the core decides; the node- and
network-level ones are in test_integrity_nodes.py.
"""

import copy
import json

import numpy as np
import pytest

from lpv_core.cli import main as lpv_main
from lpv_core.errors import LPVError
from lpv_core.gains import load_schedule
from lpv_core.integrity import (
    check_signature,
    load_or_make_key,
    verify_schedule_file,
    verify_wire,
    wire_digest,
)
from lpv_core.scenario import load_scenario
from lpv_core.wire import schedule_to_wire


@pytest.fixture(scope="module")
def sealed(tmp_path_factory):
    """schedule.json of the paper example written by `lpv synth` (and its folder)."""
    out = tmp_path_factory.mktemp("synth")
    assert lpv_main(["synth", "paper_example", "--out", str(out), "-q"]) == 0
    return out / "schedule.json"


def test_design_overrides_change_the_hash():
    """Defect 1: every override of what is solved gives another scenario hash."""
    base = load_scenario("paper_example").content_hash()
    seen = {base}
    for key, value in (("corner_fraction", 0.5), ("objective", "feasibility"),
                       ("backend", "cvxpy"), ("margin", 1e-5)):
        sc = load_scenario("paper_example")
        sc.override_design(**{key: value})
        h = sc.content_hash()
        assert h not in seen, key
        seen.add(h)
    # defaults spelled out in the file do not change it
    sc = load_scenario("paper_example")
    assert sc.content_hash() == base


def test_synth_with_another_backend_writes_another_hash(sealed, tmp_path):
    """`lpv synth --objective feasibility` is not mistaken for the default design."""
    out = tmp_path / "feas"
    assert lpv_main(["synth", "paper_example", "--out", str(out), "-q",
                     "--objective", "feasibility"]) == 0
    a, b = load_schedule(sealed), load_schedule(out / "schedule.json")
    assert a.scenario_hash != b.scenario_hash
    assert a.raw["digests"] != b.raw["digests"]
    sc = load_scenario("paper_example")
    assert a.scenario_hash == sc.content_hash()


def _tamper(raw: dict, how: str) -> dict:
    raw = copy.deepcopy(raw)
    a = raw["agents"][4]
    if how == "gain":
        a["interpolated"]["gains"][3] *= -50.0
    elif how == "nan":
        a["interpolated"]["gains"][0] = float("nan")
    elif how == "neighbors":
        a["neighbors"] = [1, 2]
    elif how == "removed":
        del raw["agents"][5:]
    elif how == "bound":
        raw["performance_bound"] = 1.0
    return raw


@pytest.mark.parametrize("how", ["gain", "nan", "neighbors", "removed", "bound"])
def test_tampered_schedule_file_is_refused(sealed, tmp_path, how):
    """Defect 2: an edited schedule.json fails its digests, with a one-line reason."""
    raw = json.loads(sealed.read_text())
    bad = tmp_path / "schedule.json"
    bad.write_text(json.dumps(_tamper(raw, how)))
    with pytest.raises(LPVError) as info:
        load_schedule(bad)
    msg = str(info.value)
    assert "\n" not in msg and str(bad) in msg
    assert "digest" in msg or "not a valid schedule" in msg


def test_untampered_file_passes_and_digest_survives_the_wire(sealed):
    raw = json.loads(sealed.read_text())
    verify_schedule_file(raw, "s.json")
    for mode in ("interpolated", "switching"):
        fields = schedule_to_wire(raw, mode)
        assert fields["digest"] == raw["digests"][mode]
        # what an agent recomputes from the received arrays (array('d') or lists)
        back = copy.deepcopy(fields)
        for a in back["agents"]:
            a["rho_grid"] = np.asarray(a["rho_grid"])
            a["gains"] = np.asarray(a["gains"])
        assert verify_wire(back, fields["digest"]) == fields["digest"]


def test_wire_digest_sees_every_field(sealed):
    raw = json.loads(sealed.read_text())
    fields = schedule_to_wire(raw, "interpolated")
    d = wire_digest(fields)
    for mutate in (lambda f: f["agents"][0]["gains"].__setitem__(0, 1.0),
                   lambda f: f["agents"][3].__setitem__("pinned", not f["agents"][3]["pinned"]),
                   lambda f: f["agents"].pop(),
                   lambda f: f.__setitem__("scenario_hash", "0" * 64),
                   lambda f: f["corner_points"].__setitem__(0, 0.0)):
        g = copy.deepcopy(fields)
        mutate(g)
        assert wire_digest(g) != d
        with pytest.raises(LPVError, match="does not match its content"):
            verify_wire(g, d)


def test_expected_hash_and_digest_are_enforced(sealed):
    fields = schedule_to_wire(json.loads(sealed.read_text()), "interpolated")
    d = fields["digest"]
    with pytest.raises(LPVError, match="expected"):
        verify_wire(fields, d, expected_hash="f" * 64)
    with pytest.raises(LPVError, match="not the expected"):
        verify_wire(fields, d, expected_digest="e" * 64)
    assert verify_wire(fields, d, expected_hash=fields["scenario_hash"],
                       expected_digest=d) == d


def test_signed_schedule_needs_the_right_key(tmp_path):
    """A schedule signed with the key passes; unsigned or another key is refused."""
    key_file = tmp_path / "key"
    key, created = load_or_make_key(key_file)
    assert created and (key_file.stat().st_mode & 0o777) == 0o600
    out = tmp_path / "signed"
    assert lpv_main(["synth", "paper_example", "--out", str(out), "-q",
                     "--key", str(key_file)]) == 0
    raw = json.loads((out / "schedule.json").read_text())
    verify_schedule_file(raw, "s.json", key)
    fields = schedule_to_wire(raw, "interpolated")
    assert check_signature(fields["digest"], fields["signature"], key)
    assert verify_wire(fields, fields["digest"], fields["signature"], key=key)
    with pytest.raises(LPVError, match="signature does not match"):
        verify_wire(fields, fields["digest"], fields["signature"], key=b"x" * 32)
    with pytest.raises(LPVError, match="not signed"):
        verify_wire(fields, fields["digest"], "", key=key)
    # a gain server without the key can recompute the digest of a changed table, but
    # not its signature
    forged = copy.deepcopy(fields)
    forged["agents"][0]["gains"][0] += 1.0
    forged_digest = wire_digest(forged)
    with pytest.raises(LPVError, match="signature"):
        verify_wire(forged, forged_digest, fields["signature"], key=key)


def test_short_key_is_refused(tmp_path):
    k = tmp_path / "k"
    k.write_bytes(b"short")
    with pytest.raises(LPVError, match="shorter than 16"):
        load_or_make_key(k)


def test_a_key_file_is_a_bounded_regular_file(tmp_path):
    """/dev/zero grew to gigabytes and a named pipe hung: neither is read at all now."""
    import os

    from lpv_core.integrity import MAX_KEY_BYTES, load_key

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for path in ("/dev/zero", fifo, tmp_path):
        with pytest.raises(LPVError, match="not a regular file"):
            load_key(path)
    big = tmp_path / "big"
    big.write_bytes(b"k" * (MAX_KEY_BYTES + 1))
    with pytest.raises(LPVError, match="larger than"):
        load_key(big)
    good = tmp_path / "good"
    good.write_bytes(os.urandom(32))
    link = tmp_path / "link"
    link.symlink_to(good)  # a link to a key file is a key file
    assert load_key(link) == good.read_bytes()


def test_binary_schedule_file_is_one_line(tmp_path):
    bad = tmp_path / "schedule.json"
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(LPVError, match="not UTF-8"):
        load_schedule(bad)
