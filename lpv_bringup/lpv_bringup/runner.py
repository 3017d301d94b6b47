# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""`lpv run`: the paper's example (or any scenario) as a live ROS 2 node network.

Starts the gain server, the plant and one agent process per follower with the commands
`ros2 run` would run (``<prefix>/lib/<pkg>/<exe>`` found through the ament index), on a
private ROS_DOMAIN_ID with localhost discovery; the plant waits until every reader it
needs is subscribed, by node name (no sleeps), runs the horizon and exits; the runner
then stops every process cleanly (SIGINT, then SIGTERM/SIGKILL after a grace period),
computes the sampled reference at the same period (and, for a realtime run, with the
measured median actuation delay) and writes ``run.json``.

The run's status is ``done`` (exit 0) only for a clean run: a run that diverged, missed
its period, lost recorded messages or saw a foreign publisher says so in ``status``,
``reason``, its last line and a non-zero exit code.

No rclpy here: the runner only manages processes, so it works wherever the workspace is
built (PyPI wheels or a real ROS 2 install).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from lpv_bringup import netns
from lpv_core.progress import cli_output, logger
from lpv_core.stats import memory_mb
from lpv_ros.topics import (
    CLOCK,
    DEFAULT_EXECUTOR,
    EXECUTORS,
    GAIN_SCHEDULE,
    PLANT_NODE,
    RECORDER_NODE,
    RHO,
    control_topic,
    parse_topic,
    state_topic,
    use_fastdds_profile,
)

__all__ = ["find_executable", "run_network", "main", "RunError", "EXIT_STATUS"]

#: Exit code of `lpv run` per run status (anything else: 1).
EXIT_STATUS = {"done": 0}
#: Seconds between two progress lines of a realtime run.
PROGRESS_SECONDS = 2.0


class RunError(RuntimeError):
    """A live run could not be completed (reported as one line by the CLI)."""


def find_executable(pkg: str, exe: str) -> Path:
    """Resolve ``ros2 run PKG EXE`` as ros2run does: ``<prefix>/lib/<pkg>/<exe>``.

    ``<prefix>`` is the first entry of AMENT_PREFIX_PATH holding the package's marker
    ``share/ament_index/resource_index/packages/<pkg>``.
    """
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if not prefix:
            continue
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", pkg)
        if marker.is_file():
            path = Path(prefix, "lib", pkg, exe)
            if path.is_file() and os.access(path, os.X_OK):
                return path
            raise RunError(f"package {pkg} found in {prefix} but it has no executable {exe}")
    raise RunError(f"package {pkg} not found on AMENT_PREFIX_PATH: build the workspace "
                   "(bash tools/setup.sh) and `source tools/ros_env.sh`")


@dataclass
class Proc:
    """One node process and what we measure of it."""

    name: str
    kind: str
    cmd: list
    popen: subprocess.Popen
    log: Path
    peak_rss_mb: float = 0.0
    cpu_seconds: float = 0.0
    cpu_before: float = 0.0  # CPU of earlier incarnations (before restarts)
    cpu_at_start: float | None = None  # CPU when the network was ready (start-up done)
    rss_mb: float = 0.0  # resident set now (the last sample)
    rss_at_start: float | None = None  # ... when the network was ready
    restarts: int = 0
    handled: bool = False  # an exit already dealt with (continue policy)
    extra: dict = field(default_factory=dict)

    @property
    def cpu_total(self) -> float:
        """CPU seconds of every incarnation of this process."""
        return self.cpu_before + self.cpu_seconds

    def sample(self) -> None:
        """Peak RSS (VmHWM) and CPU time from /proc while the process lives."""
        pid = self.popen.pid
        rss, hwm = memory_mb(pid)
        if math.isfinite(hwm):
            self.peak_rss_mb = max(self.peak_rss_mb, hwm)
        if math.isfinite(rss):
            self.rss_mb = rss
        try:
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            tick = os.sysconf("SC_CLK_TCK")
            self.cpu_seconds = (int(stat[11]) + int(stat[12])) / tick
        except (OSError, ValueError, IndexError):
            pass


#: Real-time priority of plant, agents and recorder with ``--rt-priority auto`` (the
#: default: realtime runs, where permitted): measured on 2 cores (bench/RESULTS.md) it
#: cuts late controls from ~50 % to a few %; low enough to leave the kernel's own
#: real-time threads above it.
DEFAULT_RT_PRIORITY = 10
#: The policy is SCHED_RR, and the recorder gets it too, at the same priority.  With
#: SCHED_FIFO for plant and agents only, a normal-priority recorder could livelock the
#: run (seen in a 10-minute soak and in a 60 s benchmark): a reliable writer whose
#: reader's shared-memory queue is full waits for it by yielding (Fast DDS: the agent's
#: main thread and its ``dds.asyn`` thread, each at 100 % of a core), and a yield only
#: lets threads of the same priority run, so the starved recorder never drained it.
#: At one priority, in round robin, a yield reaches the recorder and no thread holds a
#: core for longer than a quantum; the bag is complete too.
RT_POLICY = getattr(os, "SCHED_RR", None)
#: Seconds after a restart at which a restarted process gets the run's real-time policy
#: (its imports and discovery done; threads it starts later inherit the policy).
RESCHEDULE_SECONDS = 2.0
#: Process kinds that ``--rt-priority`` runs SCHED_RR (the control loop and the recorder
#: it writes to; the gain server, idle once its schedule is latched, stays normal).
RT_KINDS = ("plant", "agent", "recorder")
#: ``--scheduling``: auto (batch in lockstep, normal in realtime), normal, batch.
SCHEDULING = ("auto", "normal", "batch")
#: Process kinds that run SCHED_BATCH with ``--scheduling batch`` (lockstep's default).
#: A lockstep step is a batch computation: the plant publishes 23 messages, 20 agents
#: answer, the plant integrates.  Under SCHED_OTHER every publication wakes a reader's
#: Fast DDS thread that preempts the writer at once (wakeup preemption), so the plant's
#: burst and the agents' answers are cut into ~100 context switches a step; a
#: SCHED_BATCH thread does not preempt on wakeup and runs when a core is free.  Measured
#: (bench/RESULTS.md): lockstep +40 % steps/s one process per follower, +45 % grouped.
#: Not for realtime: there the latency from rho to u is the figure, and a woken agent
#: that waits for a slice is late (measured worse).  Same nice level, so nothing starves.
BATCH_KINDS = ("plant", "agent")


def _rt_priority(text: str) -> int | None:
    """``--rt-priority``: 'auto' (None) or an integer."""
    if text == "auto":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto or an integer, got {text!r}") \
            from None


def rt_priority_available(priority: int) -> bool:
    """True if this user may make a process SCHED_RR at ``priority`` (tried on a child)."""
    if priority <= 0 or RT_POLICY is None:
        return False
    code = ("import os; os.sched_setscheduler(0, os.SCHED_RR, "
            f"os.sched_param({int(priority)}))")
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True,
                              timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def set_policy(pid: int, policy: int, priority: int = 0) -> int:
    """Give every thread of ``pid`` the scheduling ``policy``; return how many it did.

    ``policy`` is ``os.SCHED_RR`` or ``os.SCHED_FIFO`` (with ``priority`` 1..99),
    ``os.SCHED_BATCH`` or ``os.SCHED_OTHER`` (``priority`` 0).
    """
    done = 0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0
    for tid in tids:
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
            done += 1
        except (OSError, ValueError):  # a thread that ended, or not permitted
            pass
    return done


def _batch() -> None:
    """In the child before exec: SCHED_BATCH, inherited by every thread it will start."""
    os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))


def _ros_args(params: dict, node_name: str) -> list:
    out = ["--ros-args", "-r", f"__node:={node_name}"]
    for k, v in params.items():
        if v == "" or (isinstance(v, list) and not any(v)):
            continue  # the node's default ('' / []): rcl cannot parse an empty override
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, list):
            v = "[" + ",".join(f"'{x}'" for x in v) + "]"
        out += ["-p", f"{k}:={v}"]
    return out


def _key(key_file: str | None, say) -> bytes | None:
    """The shared key of ``--key FILE`` (a new random one if FILE does not exist)."""
    if not key_file:
        return None
    from lpv_core.integrity import load_or_make_key

    key, created = load_or_make_key(key_file)
    if created:
        say(f"[run] {key_file} did not exist: wrote a new random key (mode 0600)")
    return key


def ensure_schedule(scenario: str, out: Path, say, key: bytes | None = None) -> tuple:
    """The scenario and a schedule of exactly the design this run would make.

    ``OUT/schedule.json`` is reused only if it passes its own digests (and, with a key,
    its signatures) and its scenario hash equals the effective configuration's; otherwise
    the runner says which check failed and synthesizes again.
    """
    from lpv_core.errors import LPVError
    from lpv_core.gains import load_schedule, schedule_dict
    from lpv_core.report import write_json
    from lpv_core.scenario import load_scenario

    sc = load_scenario(scenario)
    want = sc.content_hash()
    path = out / "schedule.json"
    if path.is_file():
        try:
            sched = load_schedule(path, key=key)
        except LPVError as exc:
            say(f"[run] not reusing {path}: {exc}: re-synthesizing")
        else:
            if sched.scenario_hash == want:
                say(f"[run] using {path} (scenario hash {want[:12]} and digests match)")
                return sc, sched, path
            say(f"[run] not reusing {path}: its scenario hash {sched.scenario_hash[:12]} "
                f"is not this design's {want[:12]} (another scenario or other design "
                "options): re-synthesizing")
    from lpv_core.design import synthesize

    say(f"[run] synthesizing the gain schedule of {sc.name}")
    d = synthesize(sc)
    write_json(path, schedule_dict(d, key=key))
    return sc, load_schedule(path, key=key), path


class _Network:
    """The processes of one run: start, supervise, stop."""

    def __init__(self, out: Path, env: dict, exes: dict, hosts=None,
                 rt_priority: int = 0, batch: bool = False) -> None:
        self.out, self.env, self.exes = out, env, exes
        self.batch = batch  # SCHED_BATCH for BATCH_KINDS (lockstep, see SCHEDULING)
        self.hosts = hosts  # lpv_bringup.netns.Hosts or None (everything on this host)
        self.rt_priority = rt_priority  # SCHED_RR priority of RT_KINDS (0: off)
        self.procs: list[Proc] = []
        self.placement: dict[str, int] = {}

    def start(self, name: str, kind: str, pkg: str, params: dict,
              cmd: list | None = None, host: int = 0) -> Proc:
        cmd = cmd or [str(self.exes[pkg]), *_ros_args(params, name)]
        env = self.env
        if self.hosts is not None:  # on namespaced host `host`: ip netns exec, UDP only
            cmd = [*self.hosts.exec_prefix(host), *cmd]
            env = {**env, **self.hosts.env(host)}
            self.placement[name] = host
        log = self.out / "logs" / f"{name}.log"
        pr = Proc(name, kind, cmd, self._popen(cmd, env, log, "w", kind), log)
        pr.extra["env"] = env
        self.procs.append(pr)
        return pr

    def _popen(self, cmd: list, env: dict, log: Path, mode: str,
               kind: str) -> subprocess.Popen:
        fh = open(log, mode)  # noqa: SIM115 - closed right after the process has it
        if mode == "a":
            fh.write(f"\n--- restarted by lpv run at {time.strftime('%H:%M:%S')} ---\n")
            fh.flush()
        try:
            return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    preexec_fn=_batch if self.batch and kind in BATCH_KINDS
                                    else None)
        finally:
            fh.close()

    def raise_priority(self) -> None:
        """SCHED_RR at ``rt_priority`` for every thread of the :data:`RT_KINDS` processes.

        Done once the network is ready, not at exec: a start-up (imports, discovery of
        23 participants) at real-time priority starves the recorder and the gain server,
        seen as a recorder that had not matched every control writer after 120 s.
        (SCHED_BATCH, a normal priority, is set at exec: see :data:`BATCH_KINDS`.)
        """
        for p in self.procs:
            self._schedule(p)

    def _schedule(self, p: Proc) -> None:
        if p.popen.poll() is not None:
            return
        if self.rt_priority and p.kind in RT_KINDS:  # real time wins over batch
            set_policy(p.popen.pid, RT_POLICY, self.rt_priority)

    def restart(self, p: Proc) -> None:
        """Start a process that exited again, with the same command (its log appended)."""
        p.sample()
        p.cpu_before += p.cpu_seconds
        p.cpu_seconds = 0.0
        p.popen = self._popen(p.cmd, p.extra.get("env", self.env), p.log, "a", p.kind)
        p.restarts += 1
        # the real-time policy once its start-up is done (at normal priority beside the
        # SCHED_RR network it was starved and rejoined late)
        p.extra["schedule_at"] = time.monotonic() + RESCHEDULE_SECONDS

    def sample(self) -> None:
        now = time.monotonic()
        for p in self.procs:
            p.sample()
            due = p.extra.get("schedule_at")
            if due is not None and now >= due:
                del p.extra["schedule_at"]
                self._schedule(p)


def _wait_recorder(rec: Proc, ready: Path, timeout: float,
                   matched: tuple[str, ...] = ()) -> None:
    """Wait until the recorder has subscribed to every topic and matched ``matched``.

    The recorder rewrites its ready file whenever what it has subscribed and matched
    changes.  The agents' control writers exist before the plant starts, so the runner
    waits until the recorder has matched every one of them (and the gain schedule): the
    first controls of a run are not lost to a late match.  The plant's own writers are
    checked by the plant (readers by name and matched count).
    """
    ready_by = time.perf_counter() + timeout
    while True:
        state = None
        if ready.is_file():
            try:
                state = json.loads(ready.read_text())
            except (OSError, ValueError):
                state = None
        if state is not None:
            have = {_relative(t) for t in state.get("matched", [])}
            if set(matched) <= have:
                return
        if rec.popen.poll() is not None:
            raise RunError(f"the recorder exited with code {rec.popen.returncode} "
                           f"(see {rec.log})")
        if time.perf_counter() > ready_by:
            what = ("subscribe" if state is None else
                    f"match {', '.join(sorted(set(matched) - have)[:4])}")
            raise RunError(f"the recorder did not {what} within {timeout:.0f} s "
                           f"(see {rec.log})")
        time.sleep(0.05)  # process supervision poll, not a synchronisation sleep


def _relative(topic: str) -> str:
    """A network topic name without its namespace (``/ns/agent_3/state`` -> ``agent_3/state``)."""
    parsed = parse_topic(topic)
    if parsed is None:
        return topic
    _ns, i, kind = parsed
    return state_topic(i) if kind == "state" else control_topic(i) if kind == "control" else kind


class _PlantLog:
    """Follow the plant's log while the run goes.

    It notes when the network is ready (the CPU of every process is sampled then, so
    ``cpu_seconds_per_step`` excludes start-up) and echoes the progress lines of a
    realtime run.
    """

    def __init__(self, log: Path, net: _Network, say) -> None:
        self.log, self.net, self.say, self.pos, self.last = log, net, say, 0, 0.0
        self.ready = False
        self.ready_at: float | None = None

    def poll(self) -> None:
        now = time.perf_counter()
        if self.ready and (self.say is None or now - self.last < PROGRESS_SECONDS):
            return
        self.last = now
        try:
            with open(self.log) as fh:
                fh.seek(self.pos)
                text = fh.read()
                self.pos = fh.tell()
        except OSError:
            return
        if not self.ready and "network ready" in text:
            self.ready = True
            self.ready_at = now
            self.net.raise_priority()
            for p in self.net.procs:
                p.sample()
                p.cpu_at_start, p.rss_at_start = p.cpu_total, p.rss_mb
        lines = [ln for ln in text.splitlines() if "progress:" in ln]
        if lines and self.say is not None:
            self.say("[run] " + lines[-1].split("progress:", 1)[1].strip())


def _bag_check(counts_file: Path, bag_dir: Path, res: dict, reports: dict, N: int) -> dict:
    """Compare what the recorder received with what the plant and agents published."""
    expected = {GAIN_SCHEDULE: 1}  # the one latched schedule of the run's gain server
    # steps sent again by a waiting lockstep plant are in the bag too
    k = (res.get("published_steps") or 0) + (res.get("republished_steps") or 0)
    for topic in [RHO, CLOCK, *(state_topic(i) for i in range(N + 1))]:
        expected[topic] = k
    for i in range(1, N + 1):
        rep = reports.get(i)
        if rep is not None:
            expected[control_topic(i)] = rep.get("controls_published", 0)
    received = None
    if counts_file.is_file():
        try:
            received = json.loads(counts_file.read_text()).get("received")
        except (OSError, ValueError):
            received = None
    if received is None and (bag_dir / "metadata.yaml").is_file():
        import yaml

        meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())
        info = meta.get("rosbag2_bagfile_information", {})
        received = {_relative(t["topic_metadata"]["name"]): int(t["message_count"])
                    for t in info.get("topics_with_message_count", [])}
    if received is None:
        return {"bag_messages": None, "bag_missing": None, "bag_complete": False}
    missing = {t: n - int(received.get(t, 0)) for t, n in expected.items()
               if n - int(received.get(t, 0)) > 0}
    return {"bag_messages": int(sum(int(v) for v in received.values())),
            "bag_expected": int(sum(expected.values())),
            "bag_missing": missing, "bag_complete": not missing}


def _reference(sc, sched, mode: str, h: float, T: float, delay: float = 0.0) -> float:
    from lpv_core.simulate import simulate_sampled

    tabs = {i: a.tables[mode] for i, a in sched.agents.items()}
    nb = {i: a.neighbors for i, a in sched.agents.items()}
    pn = {i: a.pinned for i, a in sched.agents.items()}
    return simulate_sampled(sc, tabs, nb, pn, period=h, horizon=T, mode=mode,
                            record_every=10 ** 9, delay=delay).J


def _cpu_per_step(procs: list[Proc], steps: int) -> dict:
    """CPU per step for every process kind, from step 0 on (start-up excluded) and total."""
    kinds: dict[str, list[Proc]] = {}
    for p in procs:
        kinds.setdefault(p.kind, []).append(p)
    steps = max(1, steps or 0)
    out = {}
    for k, ps in kinds.items():
        total = sum(p.cpu_total for p in ps)
        run = sum(p.cpu_total - (p.cpu_at_start if p.cpu_at_start is not None else 0.0)
                  for p in ps)
        out[k] = {"processes": len(ps), "cpu_seconds": round(total, 3),
                  "cpu_seconds_running": round(run, 3),
                  "cpu_seconds_per_step": run / steps,
                  "cpu_seconds_per_step_per_process": run / steps / len(ps),
                  "cpu_seconds_per_step_with_startup": total / steps}
    return out


def _judge(run: dict, res: dict, plant_rc: int | None) -> tuple[str, str | None]:
    """The run's status and reason (see the module notes).

    The plant's verdict comes first (diverged, timeout, interrupted); a run that reached
    its horizon is ``degraded`` for every reason found (the plant's late controls, a
    process that exited, a lossy bag, an integrity event), all named in ``reason``.
    """
    status, reason = res.get("status") or "failed", res.get("reason")
    if status == "done" and plant_rc not in (0, None):
        return "failed", f"plant_sim exited with code {plant_rc}"
    J = run.get("J_live")
    if status in ("done", "degraded") and (J is None or not math.isfinite(J)):
        return "diverged", "J_live is not finite"
    if status not in ("done", "degraded"):
        return status, reason
    why = [reason] if status == "degraded" and reason else []
    if run.get("process_events"):
        ev = run["process_events"][0]
        why.insert(0, f"{len(run['process_events'])} process exits, first: {ev['name']} "
                      f"exited with code {ev['code']} at {ev['wall_seconds']:.1f} s "
                      f"({ev['action']}); gaps per agent in run.json")
    if run.get("bag") is not None and run.get("bag_complete") is False:
        missing = run.get("bag_missing") or {}
        lost = sum(missing.values()) if missing else "?"
        why.append(f"the bag lost {lost} messages ({', '.join(list(missing)[:4])})")
    if run.get("integrity_events"):
        ev = run["integrity_events"][0]
        why.append(f"{len(run['integrity_events'])} integrity events, first: "
                   f"{ev['node']}: {ev['kind']} on {ev['topic']}")
    return ("degraded", "; ".join(why)) if why else ("done", None)


#: Agent processes at most in the default deployment: with localhost discovery Fast DDS
#: finds about 30 participants per host (52 were measured not to match: see bench/RESULTS.md).
MAX_AGENT_PROCESSES = 20


def default_grouping(N: int) -> int:
    """Followers per process of the default deployment: 1 up to N = 20, then grouped.

    One process per follower is the default (the deployment the paper's example is
    measured in); for larger networks the followers are spread evenly over at most
    :data:`MAX_AGENT_PROCESSES` agent_group processes, which keeps the number of DDS
    participants on the host bounded (22-23 with plant, gain server and recorder).
    """
    return max(1, math.ceil(N / MAX_AGENT_PROCESSES))


def _fresh_outputs(out: Path, record: bool) -> tuple[Path, Path, Path, Path, Path]:
    """Clear the previous run's files and return their paths.

    (bag, recorder ready file, recorder counts, agent reports, plant result); a ``bag``
    folder that is not a bag is refused, never removed.
    """
    bag_dir = out / "bag"
    ready = out / "logs" / "recorder.ready"
    counts_file = out / "logs" / "recorder_counts.json"
    reports_dir = out / "logs" / "agents"
    result_file = out / "plant_result.json"
    if reports_dir.exists():
        shutil.rmtree(reports_dir)
    if record and bag_dir.exists():  # the previous run's bag (like run.json, it is replaced)
        if not bag_dir.is_dir() or any(f.is_dir() or f.suffix not in (
                ".yaml", ".mcap", ".db3", ".truncated") for f in bag_dir.iterdir()):
            raise RunError(f"{bag_dir} exists and is not a bag: move it away")
        shutil.rmtree(bag_dir)
    for f in (ready, counts_file, result_file):
        f.unlink(missing_ok=True)
    return bag_dir, ready, counts_file, reports_dir, result_file


def _start_agents(net: _Network, N: int, hosts: int, per_process: int, mode: str,
                  executor: str, integrity: dict, reports_dir: Path,
                  shared_inputs: bool = False) -> None:
    """One agent_node per follower, or agent_group processes of ``per_process``."""
    for host, lo, hi in netns.agent_groups(N, hosts, per_process):
        if lo == hi and per_process <= 1:  # one process per follower
            net.start(f"agent_{lo}", "agent", "agent_node", {
                "agent_id": lo, "mode": mode, "executor": executor,
                "report_file": str((reports_dir / f"agent_{lo}.json").resolve()),
                **integrity}, host=host or 0)
        else:  # followers grouped (agent_group: the same nodes, one executor and hub)
            group = find_executable("agent_node", "agent_group")
            net.start(f"agents_{lo}-{hi}", "agent", "agent_node", {}, host=host or 0, cmd=[
                str(group), "--ids", f"{lo}-{hi}", "--mode", mode, "--executor", executor,
                "--expected-hash", integrity["expected_hash"],
                "--expected-digest", integrity["expected_digest"],
                *(["--key-file", integrity["key_file"]] if integrity["key_file"] else []),
                "--report-dir", str(reports_dir.resolve()),
                *(["--shared-inputs"] if shared_inputs else [])])


def _analyze_bag(bag_dir: Path, out: Path, scenario: str, say) -> dict:
    """J and the paper's figures from the recorded bag (``lpv analyze``), beside run.json."""
    say("[run] analysing the bag: J from the recording and the paper's figures")
    try:
        from lpv_bringup.analyze import analyze

        ana = analyze([bag_dir], out, scenario=scenario)
        return {"J_bag": ana.get("J"), "figures": ana.get("figures")}
    except Exception as exc:  # noqa: BLE001 - the run is done: report, keep run.json
        say(f"[run] bag analysis failed: {exc}")
        return {"J_bag": None}


def run_network(scenario: str, out_dir: str | Path, timing: str = "lockstep",
                period: float | None = None, horizon: float | None = None,
                mode: str = "interpolated", domain_id: int | None = None,
                timeout: float = 5.0, start_timeout: float = 120.0,
                run_timeout: float | None = None, quiet: bool = False,
                analyze_bag: bool = True, record: bool = True, agents_per_process: int = 0,
                executor: str = DEFAULT_EXECUTOR, key_file: str | None = None,
                on_agent_exit: str = "restart", hosts: int = 0,
                link: dict | None = None, rt_priority: int | None = None,
                shared_inputs: bool = True, scheduling: str = "auto") -> dict:
    """Run the live network once and return (and write) the run.json mapping.

    With ``record`` (the default) the bag recorder (``lpv_bringup record``) runs first and
    captures every topic of the network into ``<out>/bag`` (rosbag2, MCAP); the plant waits
    for it by name on every topic; it is stopped last, with SIGINT, after the plant
    finished and the other nodes were stopped, and its per-topic counts are compared with
    what was published (``bag_messages``, ``bag_missing``).

    With ``hosts`` = K >= 2 the nodes run on K network namespaces of their own
    (:mod:`lpv_bringup.netns`: gain server, plant and recorder on host 0, the followers
    over hosts 1..K-1, UDP only); ``link`` (keys ``host``, ``delay_ms``, ``loss_pct``,
    ``emulator``, ``cut_at``, ``cut_for``) puts faults on one follower host's link.
    """
    cli_output(quiet)
    say = logger("run").info
    out = Path(out_dir)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    key = _key(key_file, say)
    sc, sched, sched_path = ensure_schedule(scenario, out, say, key=key)
    digest = sched.raw["digests"][mode]
    h = period or sc.simulation.period
    T = horizon or sc.simulation.horizon
    steps = int(round(T / h))
    exes = {pkg: find_executable(pkg, pkg) for pkg in ("gain_server", "agent_node", "plant_sim")}
    bag_dir, ready, counts_file, reports_dir, result_file = _fresh_outputs(out, record)
    if record:
        exes["lpv_bringup"] = find_executable("lpv_bringup", "record")
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(1, 101))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    use_fastdds_profile(env, out / "logs" / "fastdds.xml")  # a user's own profile wins
    if on_agent_exit not in ON_EXIT:
        raise RunError(f"--on-agent-exit {on_agent_exit!r} is not one of {', '.join(ON_EXIT)}")
    if not hosts:  # with hosts, 0 means one agent_group process per follower host
        agents_per_process = agents_per_process or default_grouping(sc.N)
    topo = fault = None
    if hosts:
        topo = netns.Hosts(hosts, out=out / "logs", say=say).create()
    if rt_priority is None:  # auto: the control loop runs SCHED_RR in realtime
        rt_priority = DEFAULT_RT_PRIORITY if timing == "realtime" else 0
        if rt_priority and not rt_priority_available(rt_priority):
            rt_priority = 0  # not permitted here: normal priority, silently
    elif not 0 <= rt_priority <= 99:
        raise RunError(f"--rt-priority {rt_priority}: expected auto, 0 (off) or 1..99")
    elif rt_priority and not rt_priority_available(rt_priority):
        say(f"[run] --rt-priority {rt_priority}: SCHED_RR is not permitted here: "
            "plant, agents and recorder run at normal priority")
        rt_priority = 0
    if scheduling not in SCHEDULING:
        raise RunError(f"--scheduling {scheduling!r} is not one of {', '.join(SCHEDULING)}")
    if scheduling == "auto":
        scheduling = "batch" if timing == "lockstep" else "normal"
    batch = scheduling == "batch" and hasattr(os, "SCHED_BATCH")
    net = _Network(out, env, exes, hosts=topo, rt_priority=rt_priority, batch=batch)
    process_events: list[dict] = []
    integrity = {"expected_hash": sched.scenario_hash, "expected_digest": digest,
                 "key_file": str(Path(key_file).resolve()) if key_file else ""}

    say(f"[run] {sc.name}: starting gain_server, plant_sim and {sc.N} agents "
        f"(ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, {timing}, h = {1e3 * h:g} ms, "
        f"{steps} steps, executor {executor}, schedule digest {digest[:12]})")
    t0 = time.perf_counter()
    rec = plant = ready_at = None
    failure: tuple[str, str] | None = None
    try:
        if record:  # first, so it is subscribed before anything is published
            rec = net.start(RECORDER_NODE, "recorder", "lpv_bringup", {
                "output": str(bag_dir.resolve()), "num_followers": sc.N,
                "ready_file": str(ready.resolve()), "counts_file": str(counts_file.resolve()),
                "executor": executor})
        net.start("gain_server", "gain_server", "gain_server", {
            "schedule_file": str(sched_path.resolve()), "scenario": scenario, "mode": mode,
            "expected_hash": sched.scenario_hash, "key_file": integrity["key_file"],
            "executor": executor})
        _start_agents(net, sc.N, hosts, agents_per_process, mode, executor, integrity,
                      reports_dir, shared_inputs)
        if topo is not None and link:
            fault = netns.link_faults(topo, link, out, env)
        if rec is not None:
            _wait_recorder(rec, ready, start_timeout, (
                GAIN_SCHEDULE, *(control_topic(i) for i in range(1, sc.N + 1))))
        plant = net.start(PLANT_NODE, "plant", "plant_sim", {
            "scenario": scenario, "timing": timing, "period": float(h), "horizon": float(T),
            "timeout": float(timeout), "result_file": str(result_file.resolve()),
            "exit_on_done": True, "start_timeout": float(start_timeout),
            "executor": executor,
            # the recorder must be subscribed (by name) before step 0: nothing is lost
            "expected_readers": [RECORDER_NODE] if rec is not None else []})
        if fault is not None:
            fault.start()
        ready_at = _supervise(net, plant, t0, run_timeout or (start_timeout + 60.0 + (
            T * 50 if timing == "lockstep" else 3 * T)), out, say,
            say if timing == "realtime" else None, on_agent_exit, process_events)
    except RunError as exc:
        failure = ("failed", str(exc))
        raise
    except KeyboardInterrupt:
        failure = ("interrupted", "interrupted (Ctrl-C)")
        raise
    finally:
        net.sample()
        _stop_all([p for p in net.procs if p is not rec])
        if rec is not None:  # stopped last (SIGINT: drain, finalize the bag)
            _stop_all([rec], grace=15.0)
            if not (bag_dir / "metadata.yaml").is_file():
                say(f"[run] the bag was not finalized: `lpv analyze --repair {bag_dir}`")
        if fault is not None:
            fault.stop()
        if topo is not None:
            topo.destroy()
        if failure is not None:  # run.json in every case, saying what happened
            _write_failed(out, sc, sched, failure, net, process_events, result_file,
                          time.perf_counter() - t0)
    wall = time.perf_counter() - t0
    if not result_file.is_file():
        raise RunError(f"plant_sim wrote no result (exit code {plant.popen.returncode}); "
                       f"see {out / 'logs' / 'plant_sim.log'}")
    res = json.loads(result_file.read_text())
    startup = ready_at - t0 if ready_at is not None else None
    run = _collect(sc, sched, res, net, executor, timing, mode, h, T, wall, env, out, bag_dir,
                   counts_file, reports_dir, rec, say, process_events)
    run["startup_seconds"] = startup
    run["rt_priority"] = net.rt_priority  # SCHED_RR priority in effect (0: none)
    # the policy of plant and agents: rr (--rt-priority), batch or normal
    run["scheduling"] = "rr" if net.rt_priority else "batch" if net.batch else "normal"
    run["shared_inputs"] = shared_inputs
    run["agents_per_process"] = agents_per_process
    if rec is not None and analyze_bag and (bag_dir / "metadata.yaml").is_file():
        run.update(_analyze_bag(bag_dir, out, scenario, say))
    if topo is not None:  # hosts, placement, link faults, the gap of every agent
        run.update(netns.run_keys(topo, fault, res, h, net.placement, say))
    run["status"], run["reason"] = _judge(run, res, plant.popen.returncode)
    from lpv_core.report import write_json

    write_json(out / "run.json", run)
    return run


#: What `lpv run` does when a follower process (or the gain server) exits mid-run.
ON_EXIT = ("restart", "continue", "abort")
#: Restarts of one process at most; after that it is left down (continue).
MAX_RESTARTS = 5


def _write_failed(out: Path, sc, sched, failure: tuple[str, str], net: _Network,
                  process_events: list, result_file: Path, wall: float) -> None:
    """run.json of a run that did not get to its end (status failed or interrupted)."""
    from lpv_core.report import write_json

    res = {}
    if result_file.is_file():
        try:
            res = json.loads(result_file.read_text())
        except (OSError, ValueError):
            res = {}
    write_json(out / "run.json", {
        "scenario": sc.name, "scenario_hash": sched.scenario_hash,
        "status": failure[0], "reason": failure[1], "steps": res.get("steps"),
        "J_live": res.get("J"), "plant_status": res.get("status"),
        "late_controls": res.get("late_controls"), "gaps": res.get("gaps", {}),
        "process_events": process_events,
        "restarts": {p.name: p.restarts for p in net.procs if p.restarts},
        "processes": {p.name: {"returncode": p.popen.returncode, "restarts": p.restarts}
                      for p in net.procs},
        "wall_seconds": wall, "logs": str(out / "logs")})


def _supervise(net: _Network, plant: Proc, t0: float, limit: float, out: Path, say,
               progress_say, on_exit: str, events: list) -> float | None:
    """Wait for the plant to exit; deal with other processes that exit meanwhile.

    An agent (or agent group) or the gain server that exits is restarted (``restart``,
    the default: it rejoins from the latched schedule), left down (``continue``: the
    realtime plant holds its last u and records the gap), or ends the run (``abort``).
    The recorder exiting always ends the run (the bag would be incomplete).
    """
    progress = _PlantLog(plant.log, net, progress_say)
    last = 0.0
    while plant.popen.poll() is None:
        now = time.perf_counter()
        if now - t0 > limit:
            raise RunError(f"the run did not finish within {limit:.0f} s "
                           f"(see {out / 'logs'})")
        for p in net.procs:
            if p is plant or p.handled or p.popen.poll() is None:
                continue
            code = p.popen.returncode
            ev = {"name": p.name, "kind": p.kind, "code": code,
                  "wall_seconds": round(now - t0, 3)}
            if on_exit == "abort" or p.kind not in ("agent", "gain_server"):
                raise RunError(f"{p.name} exited early with code {code} (see {p.log})")
            if on_exit == "restart" and p.restarts < MAX_RESTARTS:
                say(f"[run] {p.name} exited with code {code}: restarting it "
                    f"({p.restarts + 1}/{MAX_RESTARTS})")
                net.restart(p)
                ev["action"] = "restarted"
            else:
                say(f"[run] {p.name} exited with code {code}: the run goes on without it")
                p.handled = True
                ev["action"] = "left down"
            events.append(ev)
        if now - last > 0.5:
            net.sample()
            last = now
        progress.poll()
        time.sleep(0.05)  # process supervision poll, not a synchronisation sleep
    return progress.ready_at


def _collect(sc, sched, res, net, executor, timing, mode, h, T, wall, env, out, bag_dir,
             counts_file, reports_dir, rec, say, process_events) -> dict:
    """The run.json mapping (status judged afterwards)."""
    say("[run] computing the sampled reference at the same period")
    J_ref = _reference(sc, sched, mode, h, T)
    J_live = res.get("J")
    rel = abs(J_live - J_ref) / abs(J_ref) if J_live is not None else None
    delayed = None
    if timing == "realtime" and res.get("latency_ms_p50") is not None:
        d = res["latency_ms_p50"] * 1e-3
        say(f"[run] and with the median actuation delay {1e3 * d:.3f} ms")
        delayed = _reference(sc, sched, mode, h, T, delay=d)
    reports = {}
    for f in sorted(reports_dir.glob("agent_*.json")) if reports_dir.is_dir() else []:
        try:
            rep = json.loads(f.read_text())
            reports[int(rep["agent_id"])] = rep
        except (OSError, ValueError, KeyError):
            pass
    events = [{"node": PLANT_NODE, **e} for e in res.get("events", [])]
    for i, rep in sorted(reports.items()):
        events += [{"node": f"agent_{i}", **e} for e in rep.get("events", [])]
    agents = [p for p in net.procs if p.kind == "agent"]
    run = {
        "scenario": sc.name, "scenario_hash": sched.scenario_hash,
        "schedule_digest": sched.raw["digests"][mode],
        "signed": bool(sched.raw.get("signatures")),
        "status": res.get("status"), "reason": res.get("reason"),
        "mode": timing, "gains": mode, "period": h, "horizon": T,
        "steps": res.get("steps"), "J_live": J_live, "J_reference": J_ref,
        "J_rel_diff": rel, "J_reference_delayed": delayed,
        "J_rel_diff_delayed": (abs(J_live - delayed) / abs(delayed)
                               if delayed and J_live is not None else None),
        "bound": sched.raw.get("performance_bound"),
        "rel_distance_min": res.get("rel_distance_min"),
        "rel_distance_max": res.get("rel_distance_max"),
        "late_controls": res.get("late_controls"), "late_fraction": res.get("late_fraction"),
        "missed_steps": res.get("missed_steps"),
        "missed_per_agent": res.get("missed_per_agent"),
        "overruns": res.get("overruns"),
        "latency_ms_p50": res.get("latency_ms_p50"), "latency_ms_p99": res.get("latency_ms_p99"),
        "latency_ms_max": res.get("latency_ms_max"),
        "steps_per_second": res.get("steps_per_second"),
        "wall_seconds": wall, "plant_wall_seconds": res.get("wall_seconds"),
        "domain_id": int(env["ROS_DOMAIN_ID"]),
        "executor": executor,
        "processes": {p.name: {"peak_rss_mb": round(p.peak_rss_mb, 1),
                               "cpu_seconds": round(p.cpu_total, 2),
                               "restarts": p.restarts,
                               "rss_mb_start": (round(p.rss_at_start, 1)
                                                if p.rss_at_start is not None else None),
                               "rss_mb_end": round(p.rss_mb, 1),
                               # the plant's own figure at its last step, before its
                               # end-of-run analysis allocates (rss_mb_end is after it)
                               **({"rss_mb_last_step": res.get("rss_mb_last_step")}
                                  if p.kind == "plant" else {}),
                               "returncode": p.popen.returncode} for p in net.procs},
        "cpu_seconds_per_step": _cpu_per_step(net.procs, res.get("steps")),
        "agent_peak_rss_mb_max": max((p.peak_rss_mb for p in agents), default=None),
        "controls_conflicting": res.get("conflicts", 0) + sum(
            r.get("conflicts", 0) for r in reports.values()),
        "schedules_refused": sum(r.get("schedules_refused", 0) for r in reports.values()),
        "integrity_events": events,
        "process_events": process_events,
        "restarts": {p.name: p.restarts for p in net.procs if p.restarts},
        "gaps": res.get("gaps", {}), "u_age_steps_max": res.get("u_age_steps_max", {}),
        "windows": res.get("windows", []),
        "logs": str(out / "logs"),
        "bag": str(bag_dir) if rec is not None else None,
    }
    if rec is not None:
        run.update(_bag_check(counts_file, bag_dir, res, reports, sc.N))
    return run


def _stop_all(procs: list, grace: float = 5.0) -> None:
    """SIGINT every live process, then SIGTERM and SIGKILL stragglers after ``grace``."""
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in procs if p.popen.poll() is None]
        if not alive:
            return
        for p in alive:
            try:
                os.killpg(p.popen.pid, sig)
            except ProcessLookupError:
                pass
        end = time.perf_counter() + wait
        for p in alive:
            try:
                p.popen.wait(timeout=max(0.0, end - time.perf_counter()))
            except subprocess.TimeoutExpired:
                pass


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="lpv run", description=__doc__.split("\n")[0])
    p.add_argument("scenario", help="scenario YAML file or built-in name (e.g. paper_example)")
    p.add_argument("--out", default="out", help="output folder (default out)")
    p.add_argument("--timing", choices=["lockstep", "realtime"], default="lockstep",
                   help="plant timing mode (default lockstep)")
    p.add_argument("--period", type=float, help="control period h [s] (default: scenario)")
    p.add_argument("--horizon", type=float, help="horizon [s] (default: scenario)")
    p.add_argument("--gains", choices=["interpolated", "switching"], default="interpolated",
                   help="gain schedule mode (default interpolated)")
    p.add_argument("--domain-id", type=int, dest="domain_id",
                   help="ROS_DOMAIN_ID (default: random)")
    p.add_argument("--agents-per-process", type=int, default=0, dest="agents_per_process",
                   help="followers per agent process (default 0: one process each up to "
                        f"N = {MAX_AGENT_PROCESSES}, then at most {MAX_AGENT_PROCESSES} "
                        "processes; with --hosts, one process per follower host)")
    p.add_argument("--executor", choices=list(EXECUTORS), default=DEFAULT_EXECUTOR,
                   help="executor of every node: waitset (default: per-step inputs in one "
                        "rcl wait set, the rest on rclpy's C++ EventsExecutor), events (all "
                        "on the EventsExecutor) or single (the SingleThreadedExecutor, for "
                        "comparison)")
    p.add_argument("--own-inputs", dest="shared_inputs", action="store_false",
                   help="grouped followers (--agents-per-process > 1) each subscribe to "
                        "their inputs (default: one hub subscription per topic and process, "
                        "agent_group --shared-inputs)")
    p.add_argument("--rt-priority", type=_rt_priority, default=None, metavar="PRIO",
                   help="run plant, agents and recorder SCHED_RR at this priority (1-99) "
                        "once the network is ready; 0: off; default auto: "
                        f"{DEFAULT_RT_PRIORITY} in realtime where permitted, off in lockstep")
    p.add_argument("--scheduling", choices=list(SCHEDULING), default="auto",
                   help="CPU scheduling policy of plant and agents: batch (SCHED_BATCH: "
                        "no preemption on wakeup, +40 %% lockstep steps/s), normal, or "
                        "auto (default: batch in lockstep, normal in realtime)")
    p.add_argument("--key", dest="key_file",
                   help="shared key file: the schedule is signed with it and agents accept "
                        "only signed schedules (a new random key is written if FILE is "
                        "missing)")
    p.add_argument("--on-agent-exit", choices=ON_EXIT, default="restart", dest="on_agent_exit",
                   help="when a follower process or the gain server exits mid-run: restart "
                        "it (default; it rejoins from the latched schedule), continue "
                        "without it (realtime: the plant holds its last u), or abort")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="lockstep wait for a missing control before giving up [s]")
    p.add_argument("--hosts", type=int, default=0,
                   help="run on K network namespaces of their own (root, iproute2): gain "
                        "server, plant, recorder on host 0, followers over hosts 1..K-1, "
                        "UDP only, discovery SUBNET (lpv_bringup.netns)")
    p.add_argument("--link-host", type=int, dest="link_host",
                   help="the follower host whose link gets the faults (default K-1)")
    p.add_argument("--link-delay", type=float, dest="link_delay", metavar="MS",
                   help="added delay on that link, each way [ms] (tc netem, or a relay)")
    p.add_argument("--link-loss", type=float, dest="link_loss", metavar="PCT",
                   help="loss on that link, each way [%%]")
    p.add_argument("--link-emulator", choices=["auto", "netem", "relay"], default="auto",
                   dest="link_emulator",
                   help="auto: tc netem where the kernel has it, else the userspace relay")
    p.add_argument("--link-cut", dest="link_cut", metavar="AT[:FOR]",
                   help="cut that link AT s after the plant starts stepping, restore it "
                        "FOR s later (never without FOR)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.add_argument("--no-record", dest="no_record", action="store_true",
                   help="do not record the run's topics into DIR/bag")
    return p


def final_line(run: dict, out: str | Path) -> str:
    """The one-line summary `lpv run` prints last (status first)."""
    b, lat = run["bound"], run["latency_ms_p99"]
    line = (f"{run['scenario']} live ({run['mode']}, h = {1e3 * run['period']:g} ms, "
            f"{run['steps']} steps): {run['status'].upper()}"
            f"{': ' + run['reason'] if run.get('reason') else ''}; "
            f"J_live = {run['J_live']:.6g}, J_reference = {run['J_reference']:.6f}"
            if run["J_live"] is not None else
            f"{run['scenario']} live ({run['mode']}): {run['status'].upper()}: "
            f"{run.get('reason')}; J_live = n/a")
    if run["J_rel_diff"] is not None:
        line += f" (rel. diff {run['J_rel_diff']:.2e})"
    if run.get("J_reference_delayed") is not None:
        line += f", J_reference_delayed = {run['J_reference_delayed']:.6f}"
    line += (f", bound = {'n/a' if b is None else f'{b:.4f}'}; late controls "
             f"{run['late_controls']}, latency p99 "
             f"{'n/a' if lat is None else f'{lat:.3f} ms'}")
    if run.get("bag") is not None:
        miss = run.get("bag_missing")
        line += (f"; bag {run.get('bag_messages')} messages, "
                 f"{'complete' if not miss else f'{sum(miss.values())} missing'}")
    return line + f"; {run['wall_seconds']:.1f} s -> {Path(out) / 'run.json'}"


def _link_args(args) -> dict | None:
    """The ``link`` mapping of run_network from the --link-* options (None: no faults)."""
    cut = getattr(args, "link_cut", None)
    link = {"host": getattr(args, "link_host", None),
            "delay_ms": getattr(args, "link_delay", None),
            "loss_pct": getattr(args, "link_loss", None),
            "emulator": getattr(args, "link_emulator", "auto")}
    if cut:
        at, _, dur = str(cut).partition(":")
        link["cut_at"], link["cut_for"] = float(at), float(dur) if dur else None
    if not (link["delay_ms"] or link["loss_pct"] or cut or link["emulator"] == "relay"):
        return None
    if not getattr(args, "hosts", 0):
        raise RunError("--link-delay/--link-loss/--link-cut need --hosts K")
    return link


def run_from_args(args) -> int:
    """Run with parsed arguments; print the final line; exit 0 only for status done."""
    run = run_network(args.scenario, args.out, timing=args.timing, period=args.period,
                      horizon=args.horizon, mode=args.gains, domain_id=args.domain_id,
                      timeout=args.timeout, quiet=args.quiet,
                      record=not getattr(args, "no_record", False),
                      agents_per_process=args.agents_per_process,
                      executor=getattr(args, "executor", DEFAULT_EXECUTOR),
                      key_file=getattr(args, "key_file", None),
                      on_agent_exit=getattr(args, "on_agent_exit", "restart"),
                      hosts=getattr(args, "hosts", 0) or 0, link=_link_args(args),
                      rt_priority=getattr(args, "rt_priority", None),
                      scheduling=getattr(args, "scheduling", "auto"),
                      shared_inputs=getattr(args, "shared_inputs", True))
    print(final_line(run, args.out))
    return EXIT_STATUS.get(run["status"], 1)


def main(argv: list | None = None) -> int:
    """Entry point of the ``run`` executable (also reached as ``lpv run``)."""
    args = build_parser().parse_args(argv)
    try:
        return run_from_args(args)
    except (RunError, ValueError) as exc:
        print(f"lpv run: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lpv run: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
