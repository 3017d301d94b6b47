"""The run's Fast DDS profile file: well-formed, the writer times set, a user's own kept.

What the profile does to Fast DDS (the writer's event thread no longer wakes per sample)
is measured by bench/bench_dds_profile.py.
"""

import xml.etree.ElementTree as ET

import pytest

topics = pytest.importorskip("lpv_ros.topics")

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_profile_sets_the_nack_suppression_of_every_writer():
    root = ET.fromstring(topics.fastdds_profile())
    found = root.findall(f".//{NS}nackSupressionDuration")
    assert found, "no writer sets nackSupressionDuration"
    for el in found:
        sec = float(el.findtext(f"{NS}sec", "0"))
        nsec = float(el.findtext(f"{NS}nanosec", "0"))
        assert sec + nsec * 1e-9 == pytest.approx(topics.NACK_SUPPRESSION_SECONDS)


def test_a_users_profile_wins(tmp_path):
    env = {topics.PROFILES_ENV: "users_own.xml"}
    assert topics.use_fastdds_profile(env, tmp_path / "run.xml") is False
    assert env[topics.PROFILES_ENV] == "users_own.xml" and not (tmp_path / "run.xml").exists()
    env = {}
    assert topics.use_fastdds_profile(env, tmp_path / "run.xml") is True
    assert ET.parse(env[topics.PROFILES_ENV]).getroot().tag == f"{NS}profiles"
