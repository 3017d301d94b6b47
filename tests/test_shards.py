# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A node's endpoints over several DDS participants (lpv_ros.shards), and the run's segment.

At N = 1000 one participant per node made a step cost M x R reader visits (a sample to
readers of two participants is addressed to none, and offered to every reader) and
overflowed the writer's shared-memory segment (512 samples at once): these tests check
that endpoints beyond a shard's size really live in other participants while the graph
still names the owner, that their messages are taken as before, that a whole lockstep
run with several participants per node still equals its reference bit for bit, and that
the run's profile sizes the segment to a step's states.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from lpv_ros import rclpy_private, shards, topics  # noqa: E402
from lpv_ros.drain import DrainedInputs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


@pytest.fixture
def ctx():
    """A private context on a random domain, shut down afterwards."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(uuid.uuid4().int % 200) + 1)
    yield context
    context.try_shutdown()


def _prefix(info) -> str:
    return bytes(info.endpoint_gid)[:12].hex()  # the RTPS participant of an endpoint


def test_readers_beyond_a_shard_live_in_other_participants_under_the_owners_name(ctx):
    owner = Node("recorder", namespace="/shards_test", context=ctx)
    owner._lpv_shards = shards.Shards(owner, per=2)  # 5 readers: 3 participants
    inputs = DrainedInputs(owner)
    names = [f"topic_{k}" for k in range(5)]
    subs = [inputs.subscribe(Float64, name, 10, k) for k, name in enumerate(names)]
    talker = Node("talker", namespace="/shards_test", context=ctx)
    pubs = [talker.create_publisher(Float64, name, 10) for name in names]
    try:
        assert owner._lpv_shards.participants == 3
        deadline = time.monotonic() + 20.0
        while any(p.get_subscription_count() < 1 for p in pubs):
            assert time.monotonic() < deadline, "the shard readers never matched"
            time.sleep(0.05)
        def infos() -> list:
            return [talker.get_subscriptions_info_by_topic(f"/shards_test/{n}") for n in names]

        while any(i[0].node_name == "_NODE_NAME_UNKNOWN_" for i in infos()):
            assert time.monotonic() < deadline, "the shards' node names never came"
            time.sleep(0.05)
        infos = infos()
        assert all(len(i) == 1 for i in infos)
        assert {(i[0].node_namespace, i[0].node_name) for i in infos} == {
            ("/shards_test", "recorder")}
        prefixes = [_prefix(i[0]) for i in infos]
        assert prefixes[0] == prefixes[1] != prefixes[2] == prefixes[3] != prefixes[4]
        assert len(set(prefixes)) == 3
        for k, pub in enumerate(pubs):
            pub.publish(Float64(data=float(k)))
        got: dict = {}
        ws = rclpy_private.wait_set(len(subs), ctx)  # one wait set over every context
        while len(got) < 5:
            assert time.monotonic() < deadline, f"only {sorted(got)} came"
            rclpy_private.wait_ready(ws, [rclpy_private.subscription_handle(s) for s in subs],
                                     100_000_000)
            inputs.drain(lambda key, data, _t: got.setdefault(key, data))
        assert sorted(got) == list(range(5))
        inputs.destroy()
        for name in names:  # gone from the graph (the shards' nodes stay until shutdown)
            deadline = time.monotonic() + 10.0
            while talker.count_subscribers(f"/shards_test/{name}"):
                assert time.monotonic() < deadline, f"{name} still has a reader"
                time.sleep(0.05)
    finally:
        talker.destroy_node()
        owner.destroy_node()
    added = list(owner._lpv_shards._contexts)
    assert added and all(c.ok() for c in added)
    ctx.try_shutdown()  # the owner's context ends the shards' too
    assert not any(c.ok() for c in added)


def test_a_shard_names_a_topic_as_its_owner_resolves_it(ctx):
    owner = Node("plant_sim", namespace="/ns_a", context=ctx)
    pool = shards.Shards(owner, per=1)
    node = pool.node_for(3)
    try:
        assert node is not owner and node.get_name() == "plant_sim"
        assert node.get_namespace() == "/ns_a"
        assert pool.topic_for(node, "agent_3/state") == "/ns_a/agent_3/state"
        assert pool.topic_for(owner, "agent_3/state") == "agent_3/state"
        assert pool.node_for(0) is owner and pool.node_for(3) is node
        assert pool.participants == 4
    finally:
        owner.destroy_node()
        pool.destroy()


def test_below_a_shard_everything_stays_in_the_owners_participant(ctx):
    owner = Node("agents", context=ctx)
    pool = shards.shards_of(owner)
    try:
        assert shards.shards_of(owner) is pool
        assert all(pool.node_for(i) is owner for i in range(pool.per))
        assert pool.context_for(pool.per - 1) is ctx and pool.participants == 1
    finally:
        owner.destroy_node()


def test_the_profile_sizes_the_shared_memory_segment_to_a_steps_states():
    assert topics.socket_buffer_bytes(20) == 0 and topics.socket_buffer_bytes(127) == 0
    for n in (128, 1000, 5000):
        size = topics.socket_buffer_bytes(n)
        # Fast DDS: segment = 2 x socket buffer, one buffer per 1 KiB of segment
        assert 2 * size // topics.SHM_MEAN_BUFFER_BYTES >= topics.SHM_BUFFERS_PER_STATE * (n + 1)
        root = ET.fromstring(topics.fastdds_profile(followers=n))
        rtps = root.find(f"{NS}participant/{NS}rtps")
        assert int(rtps.findtext(f"{NS}sendSocketBufferSize")) == size
        assert int(rtps.findtext(f"{NS}listenSocketBufferSize")) == size
    small = ET.fromstring(topics.fastdds_profile(followers=20))
    assert small.find(f".//{NS}sendSocketBufferSize") is None  # Fast DDS's defaults


@pytest.mark.nodes
def test_a_lockstep_run_with_several_participants_per_node_equals_its_reference(tmp_path):
    """N = 12 with 4 endpoints per participant: the plant (13 writers) in 4 participants,
    the hub, its followers and the recorder in several; J_live = J_reference bit for bit
    and the bag complete."""
    env = dict(os.environ, **{shards.SHARD_ENV: "4"})
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", "ring_chain:12", "--out",
           str(tmp_path / "run"), "--horizon", "0.1", "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["status"] == "done", (run.get("reason"), r.stderr[-2000:])
    assert run["J_live"] == run["J_reference"] and run["bag_complete"] is True
    assert run["processes"]["plant_sim"]["participants"] == 4
