"""The run's Fast DDS profile: a reliable writer's event-thread wake-ups per sample.

Fast DDS 2.14 restarts a reader's NACK-suppression timer at every sample sent to it; at
the default suppression of 0 s the timer fires at once, so every publication woke the
writer's event thread (per matched reader).  ``lpv_ros.topics.fastdds_profile`` sets a
suppression of NACK_SUPPRESSION_SECONDS.  Two processes (a writer, a reader) count the
writer's event-thread wake-ups over 400 publications, under the run's profile and, for
contrast, under the same profile without the suppression (which must show the wake-ups,
or the measurement could not tell).  Prints both counts as one JSON line.

    python bench/bench_dds_profile.py        # after `source tools/ros_env.sh`
"""

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

SAMPLES = 400

_SCRIPT = textwrap.dedent('''
    import os, sys, time
    import rclpy
    from lpv_msgs.msg import ControlInput
    from lpv_ros import qos, topics
    from lpv_ros.cdr import ControlEncoder

    def event_wakeups():
        n = 0
        for t in os.listdir("/proc/self/task"):
            try:
                if open(f"/proc/self/task/{t}/comm").read().startswith("dds.ev"):
                    st = open(f"/proc/self/task/{t}/status").read()
                    n += int(st.split("\\nvoluntary_ctxt_switches:")[1].split()[0])
            except OSError:
                pass
        return n

    rclpy.init()
    node = rclpy.create_node("profile_" + sys.argv[1])
    if sys.argv[1] == "reader":
        sub = node.create_subscription(ControlInput, "profile_check", lambda m: None,
                                       qos.profile(topics.DATA_QOS), raw=True)
        end = time.monotonic() + float(sys.argv[2])
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    else:
        pub = node.create_publisher(ControlInput, "profile_check",
                                    qos.profile(topics.DATA_WRITER_QOS))
        end = time.monotonic() + 20
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(0.3)
        enc = ControlEncoder(1, 1)
        before = event_wakeups()
        for k in range(int(sys.argv[2])):
            pub.publish(enc.encode(k, 0, 0, (0.5,), 0, 0))
            time.sleep(0.001)
        print("WAKEUPS", event_wakeups() - before, pub.get_subscription_count(), flush=True)
''')


def _event_wakeups(tmp_path, profile: str, tag: str) -> int:
    xml = tmp_path / f"{tag}.xml"
    xml.write_text(profile)
    script = tmp_path / "profile_check.py"
    script.write_text(_SCRIPT)
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(xml),
               ROS_DOMAIN_ID=str(150 + os.getpid() % 50),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    reader = subprocess.Popen([sys.executable, str(script), "reader", "30"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        out = subprocess.run([sys.executable, str(script), "writer", str(SAMPLES)], env=env,
                             capture_output=True, text=True, timeout=60)
    finally:
        reader.kill()
        reader.wait()
    line = next(x for x in out.stdout.splitlines() if x.startswith("WAKEUPS"))
    wakeups, matched = map(int, line.split()[1:])
    if matched != 1:
        raise RuntimeError(f"the writer matched {matched} readers: {out.stderr[-300:]}")
    return wakeups


def main() -> None:
    from lpv_ros import topics

    profile = topics.fastdds_profile()
    with tempfile.TemporaryDirectory() as tmp:
        with_suppression = _event_wakeups(Path(tmp), profile, "run")
        without = _event_wakeups(Path(tmp), "\n".join(
            x for x in profile.splitlines() if "nackSupressionDuration" not in x), "default")
    # at 20 ms the timer runs ~25 times over the ~0.5 s of samples; at 0 s once a sample
    print(json.dumps({"samples": SAMPLES, "event_wakeups_run_profile": with_suppression,
                      "event_wakeups_without_suppression": without}))


if __name__ == "__main__":
    main()
