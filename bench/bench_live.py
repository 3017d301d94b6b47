# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What the live view costs a realtime run: the same run without ``--live``, with it, and
with it and a client.

One invocation runs ``lpv run SCENARIO --timing realtime`` (default deployment, recorder
on) three times back to back, ``--repeat`` times over: plain; with ``--live 0`` and no
client; with ``--live 0`` and one headless Foxglove client (the ``websockets`` package)
subscribed to every channel the view advertises, reading as fast as it can.  Printed
for each run, from its run.json: status, late fraction, latency p99, CPU per step of
every process kind (plant, agent, recorder, gain_server, live_view:
``cpu_seconds_per_step``), the live view's summary (messages forwarded and dropped, slow
clients, per-step messages DDS did not deliver to it), what the client received, the
host's load average around the run, and, for the live view and the recorder, where their
CPU went by thread over the middle of the run (the main loop, Fast DDS's receive threads
``dds.shm``/``dds.udp``, the WebSocket server's ``tokio`` workers; read from /proc).
Then the targets: the view's CPU per step against the recorder's of the same run, and
the run with the view and a client against the plain one before it (late fraction,
p99).

    python bench/bench_live.py                        # 10 s at 200 Hz, paper_example
    python bench/bench_live.py --repeat 3             # three rounds, interleaved
    python bench/bench_live.py --horizon 2 --json     # a short check, one JSON object

The host's load decides the figures (a shared 2-core host varies by run): compare the
runs of one round, and repeat for a spread.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import random
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Bound of every wait (reached only if something hangs) [s].
HANG_SECONDS = 180.0
KINDS = ("plant", "agent", "recorder", "gain_server", "live_view")
#: The runs of one round: name, --live, a client.
RUNS = (("plain", False, False), ("live", True, False), ("live_client", True, True))
#: Seconds cut from both ends of a run for the per-thread CPU (start-up, shut-down).
MARGIN_SECONDS = 2.0


class Client:
    """A Foxglove WebSocket client that subscribes to every advertised channel."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.messages = 0
        self.bytes = 0
        self.channels = 0
        self.opened = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from websockets.sync.client import connect

        try:
            with connect(self.url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                         max_size=None, open_timeout=HANG_SECONDS) as ws:
                self.opened.set()
                for frame in ws:
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg.get("op") == "advertise":  # every new channel, subscribed
                            subs = [{"id": c["id"], "channelId": c["id"]}
                                    for c in msg["channels"]]
                            self.channels += len(subs)
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    elif frame[:1] == b"\x01":
                        struct.unpack_from("<IQ", frame, 1)
                        self.messages += 1
                        self.bytes += len(frame)
        except Exception:  # noqa: BLE001 - the server went away with the run
            pass
        finally:
            self.opened.set()


def _threads(pid: int) -> collections.Counter:
    """CPU ticks of process ``pid`` so far by thread name (digits and dots trimmed)."""
    out: collections.Counter = collections.Counter()
    task = Path(f"/proc/{pid}/task")
    for tid in task.iterdir() if task.is_dir() else []:
        try:
            comm = (tid / "comm").read_text().strip()
            fields = (tid / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        name = comm.rstrip("0123456789-#.") or comm
        out["tokio" if name.startswith("tokio") else name] += int(fields[11]) + int(fields[12])
    return out


class ThreadCpu:
    """CPU per step by thread of the live view and the recorder, over a run's middle."""

    def __init__(self, logs: Path, horizon: float, h: float) -> None:
        self.logs, self.horizon, self.h = logs, horizon, h
        self.result: dict = {}
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        span = self.horizon - 2 * MARGIN_SECONDS
        deadline = time.monotonic() + HANG_SECONDS
        started = time.time()
        ready = self.logs / "plant.ready"
        while not (ready.is_file() and ready.stat().st_mtime >= started - 1):
            if time.monotonic() > deadline or span <= 0:
                return
            time.sleep(0.05)  # polling the plant's ready file, as the runner does
        try:
            procs = json.loads((self.logs / "pids.json").read_text())["processes"]
        except (OSError, ValueError, KeyError):
            return
        pids = {k: v[0] for k, v in procs.items() if k in ("live_view", "recorder") and v}
        time.sleep(MARGIN_SECONDS)
        before, t0 = {k: _threads(p) for k, p in pids.items()}, time.monotonic()
        time.sleep(span)
        after, dt = {k: _threads(p) for k, p in pids.items()}, time.monotonic() - t0
        tick = os.sysconf("SC_CLK_TCK")
        steps = dt / self.h
        for k in pids:
            d = after[k]
            d.subtract(before[k])
            self.result[k] = {n: round(1e6 * v / tick / steps) for n, v in d.most_common()
                              if v > 0}


def _run(scenario: str, out: Path, horizon: float, live: bool,
         client_on: bool) -> tuple[dict, dict | None, dict, tuple]:
    """One realtime run; its run.json, the client's counts, CPU by thread, load before/after."""
    domain = random.randint(120, 200)
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", scenario, "--out", str(out),
           "--timing", "realtime", "--horizon", str(horizon), "--domain-id", str(domain),
           "-q"] + (["--live", "0"] if live else [])
    client = None
    load0 = os.getloadavg()[0]
    sampler = ThreadCpu(out / "logs", horizon, _period(scenario))
    with open(out.parent / f"{out.name}.log", "w") as log:
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        if client_on:
            ready = out / "logs" / "live_view.ready"
            deadline = time.monotonic() + HANG_SECONDS
            while not ready.is_file() and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)  # polling the view's ready file
            if ready.is_file():
                client = Client(json.loads(ready.read_text())["url"])
                client.opened.wait(HANG_SECONDS)
        p.wait(timeout=HANG_SECONDS + 30 * horizon)
    if client is not None:
        client.thread.join(timeout=30)
    sampler.thread.join(timeout=5)
    run = json.loads((out / "run.json").read_text())
    got = None if client is None else {"channels": client.channels,
                                       "messages": client.messages, "bytes": client.bytes}
    return run, got, sampler.result, (load0, os.getloadavg()[0])


def figures(run: dict, client: dict | None, threads: dict, load: tuple) -> dict:
    """The figures of one run: status, timing, CPU per step per kind, the view's summary."""
    cpu = run.get("cpu_seconds_per_step") or {}
    summary = (run.get("live_view") or {}).get("summary") or {}
    return {"status": run.get("status"), "steps": run.get("steps"),
            "late_fraction": run.get("late_fraction"),
            "latency_ms_p99": run.get("latency_ms_p99"),
            "cpu_us_per_step": {k: round(1e6 * cpu[k]["cpu_seconds_per_step"], 1)
                                for k in KINDS if k in cpu},
            "cpu_us_per_step_by_thread": threads,
            "live_view": {k: summary.get(k) for k in ("forwarded", "dropped", "slow_clients",
                                                      "dds_lost", "clients_seen")}
            if summary else None,
            "client": client, "load": [round(x, 2) for x in load]}


def _period(scenario: str) -> float:
    """The scenario's control period h [s]."""
    from lpv_core.scenario import load_scenario

    return float(load_scenario(scenario).simulation.period)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def _line(name: str, f: dict) -> str:
    cpu = ", ".join(f"{k} {v:g}" for k, v in f["cpu_us_per_step"].items())
    lf, p99 = f["late_fraction"], f["latency_ms_p99"]
    return (f"  {name:11s} {str(f['status']):9s} late {100 * (lf or 0):.3f} %, p99 "
            f"{'n/a' if p99 is None else f'{p99:.3f}'} ms, load {f['load'][0]:g}-"
            f"{f['load'][1]:g}; CPU us/step: {cpu}")


def main(argv: list[str] | None = None) -> int:
    """Run every round, print the figures (a table, or one JSON object with ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper_example")
    ap.add_argument("--horizon", type=float, default=10.0, help="seconds per run")
    ap.add_argument("--repeat", type=int, default=1, help="rounds of the three runs")
    ap.add_argument("--out", help="folder of the runs (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="one JSON object")
    a = ap.parse_args(argv)
    base = Path(a.out or tempfile.mkdtemp(prefix="bench_live_"))
    base.mkdir(parents=True, exist_ok=True)
    result = {"scenario": a.scenario, "horizon": a.horizon, "cpus": os.cpu_count(),
              "cpu_model": _cpu_model(), "out": str(base), "rounds": []}
    for r in range(a.repeat):
        rnd = {}
        for name, live, client_on in RUNS:
            rnd[name] = figures(*_run(a.scenario, base / f"{r}_{name}", a.horizon, live,
                                      client_on))
        view_vs_rec = {name: (rnd[name]["cpu_us_per_step"].get("live_view"),
                              rnd[name]["cpu_us_per_step"].get("recorder"))
                       for name in ("live", "live_client")}
        p0, p1 = rnd["plain"]["latency_ms_p99"], rnd["live_client"]["latency_ms_p99"]
        rnd["targets"] = {
            "view_cpu_le_recorder": {k: v[0] is not None and v[1] is not None and v[0] <= v[1]
                                     for k, v in view_vs_rec.items()},
            "live_client_late_le_0.1%": (rnd["live_client"]["late_fraction"] or 0) <= 1e-3,
            "live_client_done": rnd["live_client"]["status"] == "done",
            "p99_delta_ms": None if p0 is None or p1 is None else round(p1 - p0, 3)}
        result["rounds"].append(rnd)
    if a.json:
        print(json.dumps(result))
        return 0
    print(f"{a.scenario}, realtime, {a.horizon:g} s, recorder on; {result['cpu_model']}, "
          f"{result['cpus']} CPUs ({base})")
    for r, rnd in enumerate(result["rounds"]):
        print(f"round {r + 1}")
        for name, _live, _client in RUNS:
            print(_line(name, rnd[name]))
        for name in ("live", "live_client"):
            th = rnd[name]["cpu_us_per_step_by_thread"]
            print(f"  {name:11s} by thread, us/step: " + "; ".join(
                f"{k}: " + ", ".join(f"{n} {v}" for n, v in t.items()) for k, t in th.items()))
        lv, cl = rnd["live_client"]["live_view"] or {}, rnd["live_client"]["client"] or {}
        print(f"  live view: {lv.get('forwarded')} messages forwarded, {lv.get('dropped')} "
              f"dropped ({lv.get('slow_clients')} slow clients), {lv.get('dds_lost')} lost "
              f"by DDS; client: {cl.get('channels')} channels, {cl.get('messages')} "
              f"messages, {cl.get('bytes')} bytes")
        t = rnd["targets"]
        print(f"  targets: view CPU <= recorder's {t['view_cpu_le_recorder']}; with a client: "
              f"done {t['live_client_done']}, late <= 0.1 % {t['live_client_late_le_0.1%']}, "
              f"p99 {t['p99_delta_ms']:+} ms against plain" if t["p99_delta_ms"] is not None
              else f"  targets: {t}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
