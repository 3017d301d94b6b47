# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What the live view costs a realtime run: the same run without and with ``--live``.

One invocation runs ``lpv run SCENARIO --timing realtime`` (default deployment, recorder
on) twice: plain, then with ``--live 0`` and one headless Foxglove client (the
``websockets`` package) subscribed to every channel the view advertises, reading as fast
as it can.  Printed side by side, from each run's run.json: status, late fraction,
latency p99, CPU per step of every process kind (plant, agent, recorder, gain_server,
live_view: ``cpu_seconds_per_step``), the live view's summary (messages forwarded, slow
clients, per-step messages DDS did not deliver to it) and what the client received.

    python bench/bench_live.py                      # 10 s at 200 Hz, paper_example
    python bench/bench_live.py --horizon 2 --json   # a short check, one JSON object

The host's load decides the figures (a shared 2-core host varies by run): compare the
two runs of one invocation, and repeat for a spread.
"""

from __future__ import annotations

import argparse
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


def _run(scenario: str, out: Path, horizon: float, live: bool) -> tuple[dict, dict | None]:
    """One realtime run (with the live view and a client if ``live``); run.json, client."""
    domain = random.randint(120, 200)
    cmd = [sys.executable, "-m", "lpv_core.cli", "run", scenario, "--out", str(out),
           "--timing", "realtime", "--horizon", str(horizon), "--domain-id", str(domain),
           "-q"] + (["--live", "0"] if live else [])
    client = None
    with open(out.parent / f"{out.name}.log", "w") as log:
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        if live:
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
    run = json.loads((out / "run.json").read_text())
    got = None if client is None else {"channels": client.channels,
                                       "messages": client.messages, "bytes": client.bytes}
    return run, got


def figures(run: dict, client: dict | None) -> dict:
    """The figures of one run: status, timing, CPU per step per kind, the view's summary."""
    cpu = run.get("cpu_seconds_per_step") or {}
    return {"status": run.get("status"), "steps": run.get("steps"),
            "late_fraction": run.get("late_fraction"),
            "latency_ms_p99": run.get("latency_ms_p99"),
            "cpu_us_per_step": {k: round(1e6 * cpu[k]["cpu_seconds_per_step"], 1)
                                for k in KINDS if k in cpu},
            "live_view": (run.get("live_view") or {}).get("summary"), "client": client}


def main(argv: list[str] | None = None) -> int:
    """Run both, print the figures (a table, or one JSON object with ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper_example")
    ap.add_argument("--horizon", type=float, default=10.0, help="seconds per run")
    ap.add_argument("--out", help="folder of the two runs (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="one JSON object")
    a = ap.parse_args(argv)
    base = Path(a.out or tempfile.mkdtemp(prefix="bench_live_"))
    base.mkdir(parents=True, exist_ok=True)
    result = {"scenario": a.scenario, "horizon": a.horizon, "cpus": os.cpu_count(),
              "out": str(base)}
    for name, live in (("without", False), ("with_live", True)):
        run, got = _run(a.scenario, base / name, a.horizon, live)
        result[name] = figures(run, got)
    if a.json:
        print(json.dumps(result))
        return 0
    print(f"{a.scenario}, realtime, {a.horizon:g} s, recorder on ({base})")
    for name in ("without", "with_live"):
        f = result[name]
        cpu = ", ".join(f"{k} {v:g}" for k, v in f["cpu_us_per_step"].items())
        lf = f["late_fraction"]
        p99 = f["latency_ms_p99"]
        print(f"  {name:9s} {str(f['status']):9s} late {100 * (lf or 0):.3f} %, latency p99 "
              f"{'n/a' if p99 is None else f'{p99:.3f}'} ms; CPU us/step: {cpu}")
    lv, cl = result["with_live"]["live_view"] or {}, result["with_live"]["client"] or {}
    print(f"  live view: {lv.get('forwarded')} messages forwarded, {lv.get('slow_clients')} "
          f"slow clients, {lv.get('dds_lost')} lost by DDS; client: {cl.get('channels')} "
          f"channels, {cl.get('messages')} messages, {cl.get('bytes')} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
