# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A userspace link emulator: forward Ethernet frames between two interfaces with delay and loss.

``python -m lpv_bringup.linkemu A B --delay-ms D --loss-pct L`` (run inside a network
namespace, as root) opens a raw packet socket on each interface and forwards every frame
received on one to the other, each direction delayed by D ms (a FIFO: frames keep their
order) and dropped with probability L %, like ``tc netem delay D loss L`` on both ends of a
link.  It stands in for netem where the kernel is built without ``sch_netem``.

Frames the socket itself sent (PACKET_OUTGOING) are not forwarded again.  IPv4 UDP
checksums are set to 0 ("no checksum", valid for UDP over IPv4): a veth hands packet
sockets frames whose checksum the kernel has not filled in yet (checksum offload).
Timing uses ``select`` (microsecond timeouts) and ``time.monotonic``; the added delay is
D plus the relay's own forwarding time (tens of microseconds; bench/RESULTS.md, "Link
faults across namespaced hosts").
Prints ``ready`` once both sockets are bound; SIGTERM/SIGINT end it.
"""

from __future__ import annotations

import argparse
import heapq
import random
import select
import signal
import socket
import sys
import time

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4


def _open(ifname: str) -> socket.socket:
    s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.bind((ifname, 0))
    s.setblocking(False)
    return s


def _fix_checksum(frame: bytes) -> bytes:
    """Zero the UDP checksum of an IPv4 frame (untagged Ethernet); others unchanged."""
    if len(frame) < 42 or frame[12:14] != b"\x08\x00" or frame[23] != 17:
        return frame
    if int.from_bytes(frame[20:22], "big") & 0x1FFF:
        return frame  # a later fragment: no UDP header in it
    ihl = (frame[14] & 0x0F) * 4
    off = 14 + ihl + 6
    if len(frame) < off + 2:
        return frame
    return frame[:off] + b"\x00\x00" + frame[off + 2:]


def relay(a: str, b: str, delay_ms: float, loss_pct: float, seed: int = 0,
          duration: float | None = None) -> dict:
    """Forward frames between interfaces a and b until stopped; return the counts."""
    rng = random.Random(seed)
    sa, sb = _open(a), _open(b)
    other = {sa.fileno(): sb, sb.fileno(): sa}
    socks = [sa, sb]
    delay, loss = delay_ms * 1e-3, loss_pct / 100.0
    queue: list = []
    seq = 0
    counts = {"forwarded": 0, "dropped": 0}
    stop = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.append(1))
    print("ready", flush=True)
    end = None if duration is None else time.monotonic() + duration
    while not stop and (end is None or time.monotonic() < end):
        now = time.monotonic()
        while queue and queue[0][0] <= now:
            _due, _n, out, frame = heapq.heappop(queue)
            try:
                out.send(frame)
                counts["forwarded"] += 1
            except OSError:  # link down (a cut): the frame is lost, as on a wire
                counts["dropped"] += 1
        timeout = 0.5 if not queue else max(0.0, queue[0][0] - time.monotonic())
        try:
            ready, _, _ = select.select(socks, [], [], timeout)
        except InterruptedError:
            continue
        for s in ready:
            for _ in range(256):  # drain, bounded
                try:
                    frame, addr = s.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                if addr[2] == PACKET_OUTGOING:
                    continue
                if loss and rng.random() < loss:
                    counts["dropped"] += 1
                    continue
                frame = _fix_checksum(frame)
                out = other[s.fileno()]
                if delay <= 0:
                    try:
                        out.send(frame)
                        counts["forwarded"] += 1
                    except OSError:
                        counts["dropped"] += 1
                else:
                    seq += 1
                    heapq.heappush(queue, (time.monotonic() + delay, seq, out, frame))
    return counts


def main(argv: list | None = None) -> int:
    """Run the relay (the command line of the module)."""
    p = argparse.ArgumentParser(prog="python -m lpv_bringup.linkemu",
                                description=__doc__.split("\n")[0])
    p.add_argument("a", help="first interface")
    p.add_argument("b", help="second interface")
    p.add_argument("--delay-ms", type=float, default=0.0, help="added delay each way [ms]")
    p.add_argument("--loss-pct", type=float, default=0.0, help="loss each way [%%]")
    p.add_argument("--seed", type=int, default=0, help="seed of the loss draws")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    args = p.parse_args(argv)
    try:
        counts = relay(args.a, args.b, args.delay_ms, args.loss_pct, args.seed, args.duration)
    except OSError as exc:
        print(f"linkemu: {exc}", flush=True)
        return 1
    print(f"linkemu: {counts['forwarded']} frames forwarded, {counts['dropped']} dropped",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
