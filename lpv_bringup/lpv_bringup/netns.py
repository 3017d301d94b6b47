# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Several hosts on one machine: network namespaces joined by veth links and a bridge.

``lpv run --hosts K`` places the network on K hosts of its own, each a Linux network
namespace with its own network stack, loopback and one Ethernet link (a veth pair) to a
bridge that lives in one more namespace of the run::

    host 0 (gain_server, plant_sim, recorder)  --veth--+
    host 1 (followers ...)                      --veth--+-- bridge (namespace "br")
    host K-1 (followers ...)                    --veth--+

Every name carries the run's prefix ``lpvh-<pid>-`` (namespaces) or ``lh<pid>``
(interfaces, all inside those namespaces: nothing is created in the caller's network
namespace, and no address, route or firewall rule outside them is touched).  Addresses
are ``10.251.<x>.<10 + k>/24`` with ``x`` from the pid; the namespaces are isolated, so
the subnet only has to be unique inside the run.

The nodes of host k run under ``ip netns exec`` with the environment of :meth:`Hosts.env`:
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (multicast discovery on the bridge),
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (Fast DDS >= 2.13: no shared-memory transport, so
two nodes of one host also talk over UDP, as across machines) and a Fast DDS XML profile
with a short participant lease (2 s, announcements every 0.5 s) so that a cut link is
noticed, and the latched schedule re-delivered after it, within seconds.

Link faults on one host's link: added delay and loss (both directions) with ``tc netem``
where the kernel has it, else with :mod:`lpv_bringup.linkemu` (a userspace relay between
the host's veth and the bridge, in the bridge namespace: the kernels of these CI machines
are built without ``sch_netem``); a cut (the bridge side of the link set down) and its
restore at given times after the plant starts stepping (:class:`FaultPlan`).

Everything is removed by :meth:`Hosts.destroy` (processes left in the namespaces killed,
namespaces deleted, which removes their interfaces), on normal exit, after a failure and on
Ctrl-C/SIGTERM; :func:`cleanup_stale` removes the namespaces of a run whose process is
gone (matching this prefix only), and runs before every new one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from lpv_core import stop_request
from lpv_ros.topics import fastdds_profile

from .readiness import plant_ready
from .run_files import RunFiles

__all__ = ["PREFIX", "available", "cleanup_stale", "Hosts", "FaultPlan", "agent_groups",
           "host_of_agent", "gaps_per_agent", "NetnsError"]

#: Namespace name prefix of every run (``lpvh-<pid>-<name>``).
PREFIX = "lpvh"
_NS_RE = re.compile(rf"^{PREFIX}-(\d+)-\S+$")
#: Participant lease of the hosts' Fast DDS profile [s] (default Fast DDS: 20 s).
LEASE_SECONDS = 2.0
#: Upper bound of every ip/tc command [s].
CMD_TIMEOUT = 10.0

_PROFILE = """  <!-- lpv run --hosts: participants of the namespaced hosts (lpv_bringup.netns):
       UDPv4 only (also set by FASTDDS_BUILTIN_TRANSPORTS), short lease so a cut link is
       noticed within seconds. -->
  <participant profile_name="lpv_hosts" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>{lease_s}</sec><nanosec>{lease_ns}</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
"""


class NetnsError(RuntimeError):
    """The hosts could not be set up (message says why)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=CMD_TIMEOUT)
    if check and r.returncode != 0:
        raise NetnsError(f"`ip {' '.join(args)}` failed: {r.stderr.strip() or r.returncode}")
    return r


def available() -> tuple[bool, str]:
    """Say whether network namespaces can be created here (and why not)."""
    if not sys.platform.startswith("linux"):
        return False, "network namespaces need Linux"
    if shutil.which("ip") is None:
        return False, "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return False, "creating network namespaces needs root"
    probe = f"{PREFIX}-{os.getpid()}-probe"
    try:
        r = _ip("netns", "add", probe, check=False)
        if r.returncode != 0:
            return False, f"`ip netns add` failed: {r.stderr.strip()}"
        r = _ip("-n", probe, "link", "add", "lhprobe0", "type", "veth", "peer", "name",
                "lhprobe1", check=False)
        if r.returncode != 0:
            return False, f"no veth links: {r.stderr.strip()}"
        return True, ""
    except (OSError, subprocess.SubprocessError) as exc:
        return False, f"`ip` failed: {exc}"
    finally:
        _ip("netns", "del", probe, check=False)


def netem_available(ns: str, dev: str) -> bool:
    """Whether ``tc qdisc ... netem`` works (tried on a device of our own namespace)."""
    if shutil.which("tc") is None:
        return False
    r = subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root",
                        "netem", "delay", "0ms"], capture_output=True, timeout=CMD_TIMEOUT)
    if r.returncode == 0:
        subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", dev, "root"],
                       capture_output=True, timeout=CMD_TIMEOUT)
    return r.returncode == 0


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _kill_ns_pids(ns: str) -> None:
    r = _ip("netns", "pids", ns, check=False)
    pids = [int(p) for p in r.stdout.split() if p.isdigit() and int(p) != os.getpid()]
    for sig in (signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in pids if _pid_alive(p)]
        if not alive:
            return
        for p in alive:
            try:
                os.kill(p, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + 2.0
        while time.monotonic() < end and any(_pid_alive(p) for p in alive):
            time.sleep(0.05)


def _our_namespaces() -> list[str]:
    r = _ip("netns", "list", check=False)
    return [ln.split()[0] for ln in r.stdout.splitlines()
            if ln.split() and _NS_RE.match(ln.split()[0])]


def cleanup_stale(say=None) -> list[str]:
    """Delete the namespaces of earlier runs whose process is gone (this prefix only)."""
    removed = []
    for ns in _our_namespaces():
        pid = int(_NS_RE.match(ns).group(1))
        if pid == os.getpid() or _pid_alive(pid):
            continue
        _kill_ns_pids(ns)
        _ip("netns", "del", ns, check=False)
        removed.append(ns)
    if removed and say is not None:
        say(f"[hosts] removed {len(removed)} namespaces left by a killed run: "
            f"{', '.join(removed)}")
    return removed


def host_of_agent(i: int, N: int, K: int) -> int:
    """The host of follower i: followers in contiguous blocks over hosts 1..K-1."""
    m = K - 1
    return 1 + (i - 1) * m // N


def agent_groups(N: int, K: int, per_process: int) -> list[tuple[int | None, int, int]]:
    """Return the agent processes as (host, lo, hi), ``per_process`` followers each.

    No group spans two hosts; host is None without hosts; 0 with hosts: one per host.
    """
    if K <= 1:
        k = max(1, per_process)
        return [(None, lo, min(N, lo + k - 1)) for lo in range(1, N + 1, k)]
    out = []
    for h in range(1, K):
        ids = [i for i in range(1, N + 1) if host_of_agent(i, N, K) == h]
        if not ids:
            continue
        k = max(1, per_process) if per_process > 0 else len(ids)
        for j in range(0, len(ids), k):
            out.append((h, ids[j], ids[min(len(ids), j + k) - 1]))
    return out


class Hosts:
    """K namespaced hosts of one run on a bridge; a context manager (destroyed on exit)."""

    def __init__(self, count: int, out: Path | None = None, say=None,
                 followers: int = 0) -> None:
        if count < 2:
            raise NetnsError(f"--hosts {count}: at least 2 hosts (host 0 runs the plant and "
                             "the gain server, the others the followers)")
        if count > 64:
            raise NetnsError(f"--hosts {count}: at most 64")
        self.count, self.say = count, say or (lambda _m: None)
        self.followers = followers  # N of the run: its writers' heartbeat period
        self.pid = os.getpid()
        self.tag = f"lh{self.pid}"
        self.subnet = 1 + self.pid % 250
        self.ns_bridge = f"{PREFIX}-{self.pid}-br"
        self.ns = [f"{PREFIX}-{self.pid}-h{k}" for k in range(count)]
        self.dev = f"{self.tag}e"              # the host's Ethernet link (in every host)
        self.bridge = f"{self.tag}br"
        self.profile = (Path(out) if out else Path("/tmp")) / f"fastdds_hosts_{self.pid}.xml"
        self.created: list[str] = []
        self.relays: dict[int, subprocess.Popen] = {}
        self.shaped: dict[str, dict] = {}
        self.cut_hosts: set[int] = set()
        self.events: list[dict] = []
        self._old_handler = None

    # ---------------------------------------------------------------- addresses, names
    def addr(self, k: int) -> str:
        """The address of host k (inside the run's namespaces only)."""
        return f"10.251.{self.subnet}.{10 + k}"

    def port(self, k: int) -> str:
        """The bridge-side end of host k's veth link (in the bridge namespace)."""
        return f"{self.tag}p{k}"

    def exec_prefix(self, k: int) -> list[str]:
        """The command prefix that runs a process on host k."""
        return ["ip", "netns", "exec", self.ns[k]]

    def env(self, k: int) -> dict:
        """The environment of a node on host k: UDP only, discovery over the subnet."""
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
                "FASTRTPS_DEFAULT_PROFILES_FILE": str(self.profile.resolve()),
                "LPV_HOST": str(k)}

    # ---------------------------------------------------------------- set-up, tear-down
    def __enter__(self) -> Hosts:
        self.create()
        return self

    def __exit__(self, *exc) -> None:
        self.destroy()

    def create(self) -> Hosts:
        """Create the bridge namespace, the K hosts and their links."""
        cleanup_stale(self.say)
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
            # SIGTERM (e.g. a CI timeout) unwinds like Ctrl-C, so destroy() runs; a handler
            # already there (lpv run's, which never loses a stop) is kept
            self._old_handler = signal.signal(signal.SIGTERM, _sigterm_to_interrupt)
        try:
            self._create()
        except BaseException:
            self.destroy()
            raise
        return self

    def _create(self) -> None:
        lease = LEASE_SECONDS
        self.profile.parent.mkdir(parents=True, exist_ok=True)
        self.profile.write_text(fastdds_profile(_PROFILE.format(
            lease_s=int(lease), lease_ns=int(round((lease % 1) * 1e9))), self.followers))
        for ns in [self.ns_bridge, *self.ns]:
            _ip("netns", "add", ns)
            self.created.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        b = self.ns_bridge
        _ip("-n", b, "link", "add", self.bridge, "type", "bridge", "mcast_snooping", "0")
        _ip("-n", b, "link", "set", self.bridge, "up")
        for k, ns in enumerate(self.ns):
            # both ends created in our namespaces directly (never in the caller's)
            _ip("-n", ns, "link", "add", self.dev, "type", "veth", "peer", "name",
                self.port(k), "netns", b)
            _ip("-n", b, "link", "set", self.port(k), "master", self.bridge)
            _ip("-n", b, "link", "set", self.port(k), "up")
            _ip("-n", ns, "addr", "add", f"{self.addr(k)}/24", "dev", self.dev)
            _ip("-n", ns, "link", "set", self.dev, "multicast", "on", "up")
            # DDS discovery multicast (239.255.0.1) leaves through the link
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", self.dev)
        self.say(f"[hosts] {self.count} hosts {self.ns[0]} .. {self.ns[-1]} on bridge "
                 f"{self.bridge} in {b}, 10.251.{self.subnet}.0/24 (UDP only, discovery "
                 "SUBNET)")

    def destroy(self) -> None:
        """Remove everything of this run (idempotent; also after a partial set-up)."""
        for p in self.relays.values():
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=3)
        self.relays.clear()
        for ns in reversed(self.created):
            try:
                _kill_ns_pids(ns)
                _ip("netns", "del", ns, check=False)
            except (OSError, subprocess.SubprocessError):
                pass
        self.created.clear()
        # a namespace of ours that escaped the list (interrupted set-up)
        for ns in _our_namespaces():
            if ns.startswith(f"{PREFIX}-{self.pid}-"):
                _ip("netns", "del", ns, check=False)
        try:
            self.profile.unlink(missing_ok=True)
        except OSError:
            pass
        if self._old_handler is not None:
            signal.signal(signal.SIGTERM, self._old_handler)
            self._old_handler = None

    # ---------------------------------------------------------------- link faults
    def shape(self, k: int, delay_ms: float = 0.0, loss_pct: float = 0.0,
              emulator: str = "auto", seed: int = 0) -> dict:
        """Add delay and loss to host k's link, both directions; return what was done.

        ``emulator``: 'netem' (tc netem on both ends), 'relay' (lpv_bringup.linkemu), or
        'auto' (netem where the kernel has it, else the relay).
        """
        if not 0 < k < self.count:
            raise NetnsError(f"link faults on host {k}: choose a follower host "
                             f"1..{self.count - 1}")
        use = emulator
        if emulator == "auto":
            use = "netem" if netem_available(self.ns[k], self.dev) else "relay"
        if use == "netem":
            for ns, dev in ((self.ns[k], self.dev), (self.ns_bridge, self.port(k))):
                args = ["ip", "netns", "exec", ns, "tc", "qdisc", "replace", "dev", dev,
                        "root", "netem", "delay", f"{delay_ms}ms", "loss", f"{loss_pct}%"]
                r = subprocess.run(args, capture_output=True, text=True,
                                   timeout=CMD_TIMEOUT)
                if r.returncode != 0:
                    raise NetnsError(f"tc netem failed: {r.stderr.strip()}")
        elif use == "relay":
            self._relay(k, delay_ms, loss_pct, seed)
        else:
            raise NetnsError(f"unknown link emulator {emulator!r}")
        info = {"host": k, "delay_ms": delay_ms, "loss_pct": loss_pct, "emulator": use,
                "directions": "both"}
        self.shaped[str(k)] = info
        self.say(f"[hosts] host {k} link: +{delay_ms:g} ms each way, {loss_pct:g} % loss "
                 f"each way ({'tc netem' if use == 'netem' else 'userspace relay'})")
        return info

    def _relay(self, k: int, delay_ms: float, loss_pct: float, seed: int) -> None:
        """Put the relay between host k's veth and the bridge (a second veth pair)."""
        b, port = self.ns_bridge, self.port(k)
        r_end, q_end = f"{self.tag}r{k}", f"{self.tag}q{k}"
        _ip("-n", b, "link", "set", port, "nomaster")
        _ip("-n", b, "link", "add", r_end, "type", "veth", "peer", "name", q_end)
        _ip("-n", b, "link", "set", q_end, "master", self.bridge)
        for dev in (q_end, r_end):
            _ip("-n", b, "link", "set", dev, "up")
        cmd = ["ip", "netns", "exec", b, sys.executable, "-m", "lpv_bringup.linkemu",
               port, r_end, "--delay-ms", str(delay_ms), "--loss-pct", str(loss_pct),
               "--seed", str(seed)]
        p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, start_new_session=True)
        line = p.stdout.readline()  # "ready" once both sockets are bound
        if "ready" not in line:
            p.kill()
            raise NetnsError(f"the link relay did not start: {line.strip()} "
                             f"{p.stdout.read()[:400]}")
        self.relays[k] = p

    def cut(self, k: int) -> None:
        """Cut host k's link (its bridge-side end down: carrier lost on both ends)."""
        _ip("-n", self.ns_bridge, "link", "set", self.port(k), "down")
        self.cut_hosts.add(k)
        self.events.append({"event": "cut", "host": k, "wall_time": time.time()})
        self.say(f"[hosts] host {k}: link cut")

    def restore(self, k: int) -> None:
        """Restore host k's link."""
        _ip("-n", self.ns_bridge, "link", "set", self.port(k), "up")
        self.cut_hosts.discard(k)
        self.events.append({"event": "restore", "host": k, "wall_time": time.time()})
        self.say(f"[hosts] host {k}: link restored")

    def describe(self, placement: dict | None = None) -> dict:
        """What run.json records of the hosts."""
        return {"count": self.count, "namespaces": list(self.ns), "bridge": self.bridge,
                "addresses": {str(k): self.addr(k) for k in range(self.count)},
                "transport": "UDPv4 (FASTDDS_BUILTIN_TRANSPORTS), no shared memory",
                "discovery_range": "SUBNET", "lease_seconds": LEASE_SECONDS,
                "placement": placement or {}, "link": dict(self.shaped),
                "events": list(self.events)}


def _sigterm_to_interrupt(signum, frame):
    if stop_request.in_import(frame):  # raised into an import it would be lost: later
        stop_request.deliver_after_import(signum)
        return
    raise KeyboardInterrupt("SIGTERM")


def link_faults(hosts: Hosts, link: dict, out: Path, env: dict) -> FaultPlan | None:
    """Shape one follower host's link now; return its cut plan (not started) or None.

    ``link``: ``host`` (default the last host), ``delay_ms``, ``loss_pct`` (each way),
    ``emulator`` ('auto' | 'netem' | 'relay'), ``seed``, ``cut_at`` and ``cut_for`` [s
    after the plant starts stepping].
    """
    k = int(link.get("host") or hosts.count - 1)
    if link.get("delay_ms") or link.get("loss_pct") or link.get("emulator") == "relay":
        hosts.shape(k, float(link.get("delay_ms") or 0.0), float(link.get("loss_pct") or 0.0),
                    emulator=link.get("emulator") or "auto", seed=int(link.get("seed") or 0))
    if link.get("cut_at") is None:
        return None
    files = RunFiles(Path(out))
    plan = FaultPlan(hosts, k, float(link["cut_at"]), link.get("cut_for"), files.plant_ready)
    plan.start_probe(env, files.logs / f"schedule_probe_h{k}.json")
    return plan


class FaultPlan(threading.Thread):
    """Cut host k's link ``cut_at`` s after the plant starts stepping, restore it later.

    The restore comes ``cut_for`` s after the cut (never if None).  Start time: the
    ``wall_time`` of the plant's ready file (:func:`lpv_bringup.readiness.plant_ready`).

    A :mod:`lpv_bringup.schedule_probe` on that host counts the deliveries of the latched
    schedule (again after the restore, once the leases expired during the cut).
    """

    def __init__(self, hosts: Hosts, host: int, cut_at: float, cut_for: float | None,
                 ready_file: Path, limit: float = 600.0) -> None:
        super().__init__(daemon=True, name="lpv-faults")
        self.hosts, self.host, self.cut_at, self.cut_for = hosts, host, cut_at, cut_for
        self.ready_file, self.limit = Path(ready_file), limit
        self.stop_event = threading.Event()
        self.t_start: float | None = None
        self.t_cut: float | None = None
        self.t_restore: float | None = None
        self.error: str | None = None
        self.probe: subprocess.Popen | None = None
        self.probe_file: Path | None = None

    def start_probe(self, env: dict, path: Path) -> None:
        """Start the schedule probe on the cut host (its output: ``path``)."""
        path.unlink(missing_ok=True)
        self.probe_file = path
        log = open(path.with_suffix(".log"), "w")  # noqa: SIM115 - closed below
        self.probe = subprocess.Popen(
            [*self.hosts.exec_prefix(self.host), sys.executable, "-m",
             "lpv_bringup.schedule_probe", str(path)],
            env={**env, **self.hosts.env(self.host)}, stdin=subprocess.DEVNULL,
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        log.close()

    def probe_data(self) -> dict:
        """What the probe saw: ``deliveries`` (wall times) and ``writers`` ([t, count])."""
        try:
            return json.loads(self.probe_file.read_text())
        except (OSError, ValueError, AttributeError):
            return {}

    def deliveries(self) -> list[float]:
        """Wall times the probe received the latched schedule."""
        return self.probe_data().get("deliveries", [])

    def run(self) -> None:
        """Wait for the plant's start, cut, wait, restore (the thread's body)."""
        end = time.monotonic() + self.limit
        try:
            while (ready := plant_ready(self.ready_file)) is None:
                if self.stop_event.wait(0.02) or time.monotonic() > end:
                    return
            self.t_start = float(ready.get("wall_time") or time.time())
            if self.stop_event.wait(max(0.0, self.t_start + self.cut_at - time.time())):
                return
            self.hosts.cut(self.host)
            self.t_cut = time.time()
            if self.cut_for is None or self.stop_event.wait(self.cut_for):
                return
            self.hosts.restore(self.host)
            self.t_restore = time.time()
        except Exception as exc:  # noqa: BLE001 - reported in run.json
            self.error = str(exc)

    def stop(self) -> None:
        """End the plan (the run is over); join the thread; stop the probe."""
        self.stop_event.set()
        if self.is_alive():
            self.join(timeout=5)
        if self.probe is not None and self.probe.poll() is None:
            self.probe.send_signal(signal.SIGINT)
            try:
                self.probe.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.probe.kill()
                self.probe.wait(timeout=5)

    def describe(self, h: float, handshake: tuple[float, int] | None = None) -> dict:
        """The plan and when it acted, in wall seconds after the start and in steps.

        ``handshake``: the plant's start handshake (seconds, steps): its steps went out
        as fast as they were answered, and the clock counts from its end.
        """
        def rel(t):
            return None if t is None or self.t_start is None else round(t - self.t_start, 4)

        def step(t):
            if rel(t) is None:
                return None
            if handshake is None:
                return int(rel(t) / h)
            seconds, steps = handshake
            if rel(t) < seconds:
                return int(steps * rel(t) / seconds)
            return steps + int((rel(t) - seconds) / h)
        return {"host": self.host, "cut_at": self.cut_at, "cut_for": self.cut_for,
                "cut_after_s": rel(self.t_cut), "restored_after_s": rel(self.t_restore),
                "cut_step_approx": step(self.t_cut),
                "restore_step_approx": step(self.t_restore),
                "schedule_deliveries_after_s": [rel(t) for t in self.deliveries()],
                # the cut host's view of the gain server's latched writer: matched count
                # at every change (0 once the lease expired during the cut, 1 again once
                # discovery found it after the restore)
                "schedule_writers_after_s": [[rel(t), n] for t, n in
                                             self.probe_data().get("writers", [])],
                "error": self.error}


def _writer_line(writers: list) -> str:
    lost = next((t for t, n in writers if n == 0 and t is not None and t > 0), None)
    back = next((t for t, n in writers if n > 0 and lost is not None and t > lost), None)
    if lost is None:
        return "; the schedule writer stayed matched on that host"
    return (f"; the schedule writer unmatched at {lost:.2f} s (lease), matched again at "
            f"{back:.2f} s" if back is not None else f"; schedule writer lost at {lost:.2f} s")


def run_keys(hosts: Hosts, plan: FaultPlan | None, res: dict, h: float, placement: dict,
             say=None) -> dict:
    """The run.json keys of a run on hosts; says once which agents a cut left unreachable.

    ``hosts`` (namespaces, addresses, placement, link shaping, cut/restore events),
    ``link_cut`` (:meth:`FaultPlan.describe`, or None) and ``gaps_per_agent``
    (:func:`gaps_per_agent`); with a cut, ``cut_gap_per_agent``: each agent of the cut host
    (``cut_host_agents``) with its gap that overlaps the cut ([first, last] step), and
    ``rejoined_per_agent``: the first step after the restore whose control arrived in
    time.
    """
    gaps = gaps_per_agent(res.get("missed_by_step"), h)
    out = {"hosts": hosts.describe(placement), "gaps_per_agent": gaps, "link_cut": None}
    if plan is None:
        return out
    seconds, steps = res.get("start_handshake_seconds"), res.get("start_handshake_steps")
    d = plan.describe(h, (seconds, steps) if seconds and steps else None)
    out["link_cut"] = d
    c0, c1 = d["cut_step_approx"], d["restore_step_approx"]
    if c0 is None:
        return out
    if res.get("timing") == "lockstep":  # wall time is not sim time: every gap counts
        d["cut_step_approx"] = d["restore_step_approx"] = None
        c0, c1 = 0, d["restore_step_approx"]
    steps = int(res.get("steps") or 0)
    N = len(res.get("missed_per_agent") or {})
    on_host = {str(i) for i in range(1, N + 1) if host_of_agent(i, N, hosts.count) == plan.host}
    missed = {int(k): set(v) for k, v in (res.get("missed_by_step") or {}).items()}
    cut_gap, rejoined = _cut_gaps(gaps, on_host, missed, c0, c1, steps)
    out["cut_gap_per_agent"] = cut_gap
    out["rejoined_per_agent"] = rejoined
    out["cut_host_agents"] = sorted(on_host, key=int)
    if say is not None and cut_gap:
        say(_cut_line(plan.host, c0, cut_gap, rejoined, h,
                      d.get("schedule_writers_after_s") or []))
    return out


def _cut_gaps(gaps: dict, on_host: set[str], missed: dict, c0: int, c1: int | None,
              steps: int) -> tuple[dict, dict]:
    """Each cut-host agent's gap overlapping the cut, and the step it rejoined from."""
    cut_gap, rejoined = {}, {}
    for i, g in gaps.items():
        if i not in on_host:
            continue
        over = [ab for ab in g["gaps"] if ab[1] >= c0 and (c1 is None or ab[0] <= c1)]
        if over:
            cut_gap[i] = [over[0][0], over[-1][1]] if len(over) == 1 else \
                max(over, key=lambda ab: ab[1] - ab[0])
    for i in cut_gap:
        start = cut_gap[i][1] + 1
        rejoined[i] = next((k for k in range(start, steps) if int(i) not in missed.get(k, ())),
                           None) if c1 is not None else None
    return cut_gap, rejoined


def _cut_line(host: int, c0: int, cut_gap: dict, rejoined: dict, h: float,
              writers: list) -> str:
    """The one line that names the agents a cut left unreachable."""
    ids = sorted(cut_gap, key=int)
    longest = max(cut_gap[i][1] - cut_gap[i][0] + 1 for i in ids)
    back = [rejoined[i] for i in ids if rejoined.get(i) is not None]
    return (f"[hosts] host {host} cut at step ~{c0}: unreachable "
            f"{', '.join('agent_' + i for i in ids)} (longest gap {longest} steps = "
            f"{longest * h:.3f} s)"
            + (f"; rejoined from step {min(back)}" if back else "; not rejoined")
            + _writer_line(writers))


def gaps_per_agent(missed_by_step: dict | None, h: float | None = None) -> dict:
    """The late-control gaps of every agent from the plant's ``missed_by_step``.

    A gap is a run of consecutive steps whose control of that agent was late (realtime)
    or missing (lockstep).  Returns ``{agent: {"gaps": [[first, last], ...],
    "longest_steps": n, "longest_seconds": n h, "late_steps": total}}`` for every agent
    with at least one late step.
    """
    per: dict[int, list[int]] = {}
    for k, ids in (missed_by_step or {}).items():
        for i in ids:
            per.setdefault(int(i), []).append(int(k))
    out = {}
    for i in sorted(per):
        steps = sorted(per[i])
        gaps, lo, prev = [], steps[0], steps[0]
        for s in steps[1:]:
            if s != prev + 1:
                gaps.append([lo, prev])
                lo = s
            prev = s
        gaps.append([lo, prev])
        longest = max(b - a + 1 for a, b in gaps)
        out[str(i)] = {"gaps": gaps, "longest_steps": longest,
                       "longest_seconds": None if h is None else round(longest * h, 6),
                       "late_steps": len(steps)}
    return out
