# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""How long every node and ``lpv run`` take to stop after a SIGINT/SIGTERM sent while starting.

The target (the holding-on-any-host issue): every node and ``lpv run`` stop within 5 s of
SIGINT or SIGTERM sent at any time from 0.1 s after start.  Each executable is started as
``ros2 run`` starts it, as a background job of a script would (SIGINT inherited ignored),
signalled 0.1, 0.3, 0.6, 1.0 and 1.5 s after its start, and timed until it has exited;
the table prints the worst stop time per executable and signal.  ``tests/test_shutdown.py``
checks the mechanism with a 10x margin; this prints the figures.

    python bench/bench_signals.py            # every node and lpv run
    python bench/bench_signals.py --repeat 3
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

AT = (0.1, 0.3, 0.6, 1.0, 1.5)


def _commands(schedule: Path, tmp: Path) -> dict:
    from lpv_bringup.processes import find_executable

    def exe(pkg: str, name: str) -> str:
        return str(find_executable(pkg, name))

    return {
        "gain_server": [exe("gain_server", "gain_server"), "--ros-args", "-p",
                        f"schedule_file:={schedule}"],
        "agent_node": [exe("agent_node", "agent_node"), "--ros-args", "-p", "agent_id:=3"],
        "agent_group": [exe("agent_node", "agent_group"), "--ids", "1-20", "--shared-inputs"],
        "plant_sim": [exe("plant_sim", "plant_sim"), "--ros-args", "-p",
                      f"result_file:={tmp / 'plant.json'}"],
        "recorder": [exe("lpv_recorder", "record"), "--ros-args", "-p",
                     f"output:={tmp / 'bag'}", "-p", "num_followers:=20"],
        "lpv_run": [exe("lpv_core", "lpv"), "run", "paper_example", "--horizon", "0.2",
                    "--out", str(tmp / "run"), "--no-record", "-q"],
    }


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def stop_time(cmd: list[str], sig: int, at: float, cwd: Path) -> float:
    """Seconds from the signal to the process's exit (inf: still running after 30 s)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(201, 230)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                         cwd=cwd, preexec_fn=_ignore_sigint)
    time.sleep(max(0.0, at - (time.monotonic() - t0)))
    t1 = time.monotonic()
    p.send_signal(sig)
    try:
        p.wait(30)
        return time.monotonic() - t1
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        return float("inf")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    from lpv_core.cli import main as lpv_main

    with tempfile.TemporaryDirectory(prefix="bench_signals_") as d:
        tmp = Path(d)
        assert lpv_main(["synth", "paper_example", "--out", str(tmp / "synth"), "-q"]) == 0
        cmds = _commands(tmp / "synth" / "schedule.json", tmp)
        print(f"# bench_signals  {time.strftime('%Y-%m-%d %H:%M')}  "
              f"{os.cpu_count()} cores  signals at {', '.join(map(str, AT))} s after start")
        print("| executable | signal | worst stop [s] | per start time [s] |")
        print("|---|---|---|---|")
        worst_all = 0.0
        for name, cmd in cmds.items():
            for sig in (signal.SIGINT, signal.SIGTERM):
                times = []
                for at in AT:
                    for k in range(args.repeat):
                        run = tmp / f"{name}_{sig.name}_{at}_{k}"
                        run.mkdir()
                        cmd_k = [c.replace(str(tmp / "run"), str(run / "run"))
                                 .replace(str(tmp / "bag"), str(run / "bag")) for c in cmd]
                        times.append((at, stop_time(cmd_k, sig, at, run)))
                worst = max(t for _, t in times)
                worst_all = max(worst_all, worst)
                per = ", ".join(f"{at}: {t:.2f}" for at, t in times)
                print(f"| {name} | {sig.name} | {worst:.2f} | {per} |", flush=True)
        print(f"worst of all: {worst_all:.2f} s (target <= 5 s)")
    return 0 if worst_all <= 5.0 else 1


if __name__ == "__main__":
    sys.exit(main())
