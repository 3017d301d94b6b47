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


def test_a_node_started_by_hand_gets_the_runs_profile(tmp_path, monkeypatch):
    """hand_run_profile: the profile lpv run writes, named in the environment, once."""
    monkeypatch.setattr(topics.tempfile, "gettempdir", lambda: str(tmp_path))
    env: dict = {}
    path = topics.hand_run_profile(env)
    assert path is not None and env[topics.PROFILES_ENV] == str(path)
    assert path.parent == tmp_path and path.read_text() == topics.fastdds_profile()
    assert topics.hand_run_profile(dict(env)) is None  # named already: left alone
    path.write_text("stale")  # a file of another content under the name is replaced
    assert topics.hand_run_profile({}) == path and path.read_text() == topics.fastdds_profile()
    env = {topics.PROFILES_ENV: "users_own.xml"}
    assert topics.hand_run_profile(env) is None and env[topics.PROFILES_ENV] == "users_own.xml"


def test_a_hand_run_node_process_runs_on_the_profile(tmp_path):
    """spin.init (every node's main) names the profile before rclpy.init, in the process."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != topics.PROFILES_ENV}
    env["TMPDIR"] = str(tmp_path)
    code = ("import os\nfrom lpv_ros import spin, topics\nstop = spin.init([])\n"
            "print(os.environ.get(topics.PROFILES_ENV))\nimport rclpy\nrclpy.try_shutdown()\n")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    named = r.stdout.strip().splitlines()[-1]
    assert named.startswith(str(tmp_path)) and open(named).read() == topics.fastdds_profile()
