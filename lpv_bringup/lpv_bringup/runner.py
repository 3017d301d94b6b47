# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""`lpv run`: the paper's example (or any scenario) as a live ROS 2 node network.

Starts the gain server, the plant and one agent process per follower with the commands
`ros2 run` would run (``<prefix>/lib/<pkg>/<exe>`` found through the ament index), on a
private ROS_DOMAIN_ID with localhost discovery; the plant waits until every subscription
it needs is matched (no sleeps), runs the horizon and exits; the runner then stops every
process cleanly (SIGINT, then SIGTERM/SIGKILL after a grace period), computes the sampled
reference at the same period and writes ``run.json``.

No rclpy here: the runner only manages processes, so it works wherever the workspace is
built (PyPI wheels or a real ROS 2 install).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["find_executable", "run_network", "main"]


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
    cmd: list
    popen: subprocess.Popen
    log: Path
    peak_rss_mb: float = 0.0
    cpu_seconds: float = 0.0
    returncode: int | None = None
    extra: dict = field(default_factory=dict)

    def sample(self) -> None:
        """Peak RSS (VmHWM) and CPU time from /proc while the process lives."""
        pid = self.popen.pid
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    self.peak_rss_mb = max(self.peak_rss_mb, int(line.split()[1]) / 1024)
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            tick = os.sysconf("SC_CLK_TCK")
            self.cpu_seconds = (int(stat[11]) + int(stat[12])) / tick
        except (OSError, ValueError, IndexError):
            pass


def _ros_args(params: dict, node_name: str) -> list:
    out = ["--ros-args", "-r", f"__node:={node_name}"]
    for k, v in params.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        out += ["-p", f"{k}:={v}"]
    return out


def _ensure_schedule(scenario: str, out: Path, say) -> tuple:
    from lpv_core.gains import load_schedule, schedule_dict
    from lpv_core.report import write_json
    from lpv_core.scenario import load_scenario

    sc = load_scenario(scenario)
    path = out / "schedule.json"
    if path.is_file():
        try:
            sched = load_schedule(path)
            if sched.scenario_hash == sc.content_hash():
                say(f"[run] using {path} (scenario hash matches)")
                return sc, sched, path
            say(f"[run] {path} is for another scenario (hash mismatch): re-synthesizing")
        except Exception as exc:  # a stale or broken file is replaced, never trusted
            say(f"[run] {path} unusable ({exc}): re-synthesizing")
    from lpv_core.design import synthesize

    say(f"[run] synthesizing the gain schedule of {sc.name}")
    d = synthesize(sc, progress=say)
    write_json(path, schedule_dict(d))
    return sc, load_schedule(path), path


def run_network(scenario: str, out_dir: str | Path, timing: str = "lockstep",
                period: float | None = None, horizon: float | None = None,
                mode: str = "interpolated", domain_id: int | None = None,
                timeout: float = 5.0, start_timeout: float = 120.0,
                run_timeout: float | None = None, quiet: bool = False,
                analyze_bag: bool = True,
                record: bool = True, agents_per_process: int = 1) -> dict:
    """Run the live network once and return (and write) the run.json mapping.

    With ``record`` (the default) the bag recorder (``lpv_bringup record``) runs first and
    captures every topic of the network into ``<out>/bag`` (rosbag2, MCAP); it is stopped
    last, with SIGINT, after the plant finished and the other nodes were stopped.
    """
    def say(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)

    out = Path(out_dir)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    sc, sched, sched_path = _ensure_schedule(scenario, out, say)
    h = period or sc.simulation["period"]
    T = horizon or sc.simulation["horizon"]
    steps = int(round(T / h))
    exes = {pkg: find_executable(pkg, pkg) for pkg in ("gain_server", "agent_node", "plant_sim")}
    # --- recorder: executable, bag folder, ready file ---
    bag_dir = out / "bag"
    ready = out / "logs" / "recorder.ready"
    if record:
        exes["lpv_bringup"] = find_executable("lpv_bringup", "record")
        if bag_dir.exists():  # the previous run's bag (like run.json, it is replaced)
            if not bag_dir.is_dir() or any(f.is_dir() or f.suffix not in (
                    ".yaml", ".mcap", ".db3", ".truncated") for f in bag_dir.iterdir()):
                raise RunError(f"{bag_dir} exists and is not a bag: move it away")
            shutil.rmtree(bag_dir)
        ready.unlink(missing_ok=True)
    rec = None
    # --- end recorder ---
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(1, 101))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    result_file = out / "plant_result.json"
    if result_file.exists():
        result_file.unlink()
    procs: list[Proc] = []

    def start(name: str, pkg: str, params: dict, cmd: list | None = None) -> Proc:
        cmd = cmd or [str(exes[pkg]), *_ros_args(params, name)]
        log = out / "logs" / f"{name}.log"
        fh = open(log, "w")  # noqa: SIM115 - closed with the process below
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        fh.close()
        pr = Proc(name, cmd, p, log)
        procs.append(pr)
        return pr

    say(f"[run] {sc.name}: starting gain_server, plant_sim and {sc.N} agents "
        f"(ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, {timing}, h = {1e3 * h:g} ms, "
        f"{steps} steps)")
    t0 = time.perf_counter()
    status = "error"
    try:
        if record:  # --- recorder: first, so it is subscribed before anything is published ---
            rec = start("recorder", "lpv_bringup", {
                "output": str(bag_dir.resolve()), "num_followers": sc.N,
                "ready_file": str(ready.resolve())})
        start("gain_server", "gain_server", {"schedule_file": str(sched_path.resolve()),
                                             "scenario": scenario, "mode": mode})
        if agents_per_process <= 1:  # the default: one process per follower
            for i in range(1, sc.N + 1):
                start(f"agent_{i}", "agent_node", {"agent_id": i, "mode": mode})
        else:  # followers grouped, k per process (agent_group: same nodes, one executor)
            group = find_executable("agent_node", "agent_group")
            for lo in range(1, sc.N + 1, agents_per_process):
                hi = min(sc.N, lo + agents_per_process - 1)
                start(f"agents_{lo}-{hi}", "agent_node", {},
                      cmd=[str(group), "--ids", f"{lo}-{hi}", "--mode", mode])
        if rec is not None:  # --- recorder: wait until it has subscribed to every topic ---
            ready_by = time.perf_counter() + start_timeout
            while not ready.is_file():
                if rec.popen.poll() is not None:
                    raise RunError(f"the recorder exited with code {rec.popen.returncode} "
                                   f"(see {rec.log})")
                if time.perf_counter() > ready_by:
                    raise RunError(f"the recorder did not subscribe within {start_timeout:.0f} s "
                                   f"(see {rec.log})")
                time.sleep(0.05)  # process supervision poll, not a synchronisation sleep
        plant = start("plant_sim", "plant_sim", {
            "scenario": scenario, "timing": timing, "period": float(h), "horizon": float(T),
            "timeout": float(timeout), "result_file": str(result_file.resolve()),
            "exit_on_done": True, "start_timeout": float(start_timeout),
            # --- recorder: its subscriptions are extra readers of every state topic and of
            # rho; a plant that declares `extra_readers` waits for them too (and does not
            # mistake the recorder for a missing agent); an undeclared override is ignored.
            **({"extra_readers": 1} if rec is not None else {})})
        limit = run_timeout or (start_timeout + 60.0 + (T * 50 if timing == "lockstep"
                                                       else 3 * T))
        last = 0.0
        while plant.popen.poll() is None:
            now = time.perf_counter()
            if now - t0 > limit:
                raise RunError(f"the run did not finish within {limit:.0f} s "
                               f"(see {out / 'logs'})")
            dead = [p for p in procs if p is not plant and p.popen.poll() is not None]
            if dead:
                raise RunError(f"{dead[0].name} exited early with code "
                               f"{dead[0].popen.returncode} (see {dead[0].log})")
            if now - last > 0.5:
                for p in procs:
                    p.sample()
                last = now
            time.sleep(0.05)  # process supervision poll, not a synchronisation sleep
        plant.returncode = plant.popen.returncode
        status = "done" if plant.returncode == 0 else "failed"
    finally:
        for p in procs:
            p.sample()
        _stop_all([p for p in procs if p is not rec])
        if rec is not None:  # --- recorder: stopped last (SIGINT: drain, finalize the bag) ---
            _stop_all([rec], grace=15.0)
            if not (bag_dir / "metadata.yaml").is_file():
                say(f"[run] the bag was not finalized: `lpv analyze --repair {bag_dir}`")
    wall = time.perf_counter() - t0
    if not result_file.is_file():
        raise RunError(f"plant_sim wrote no result (exit code {plant.returncode}); see "
                       f"{out / 'logs' / 'plant_sim.log'}")
    res = json.loads(result_file.read_text())
    say("[run] computing the sampled reference at the same period")
    from lpv_core.simulate import simulate_sampled

    tabs = {i: a.tables[mode] for i, a in sched.agents.items()}
    nb = {i: a.neighbors for i, a in sched.agents.items()}
    pn = {i: a.pinned for i, a in sched.agents.items()}
    ref = simulate_sampled(sc, tabs, nb, pn, period=h, horizon=T, mode=mode,
                           record_every=10 ** 9)
    J_live = res.get("J")
    rel = abs(J_live - ref.J) / abs(ref.J) if J_live is not None else None
    agents = [p for p in procs if p.name.startswith("agent")]
    run = {
        "scenario": sc.name, "scenario_hash": sc.content_hash(), "status": res.get("status",
                                                                                   status),
        "mode": timing, "gains": mode, "period": h, "horizon": T,
        "steps": res.get("steps"), "J_live": J_live, "J_reference": ref.J,
        "J_rel_diff": rel, "bound": sched.raw.get("performance_bound"),
        "rel_distance_min": res.get("rel_distance_min"),
        "rel_distance_max": res.get("rel_distance_max"),
        "missed_steps": res.get("missed_steps"),
        "missed_per_agent": res.get("missed_per_agent"),
        "latency_ms_p50": res.get("latency_ms_p50"), "latency_ms_p99": res.get("latency_ms_p99"),
        "steps_per_second": res.get("steps_per_second"),
        "wall_seconds": wall, "plant_wall_seconds": res.get("wall_seconds"),
        "domain_id": int(env["ROS_DOMAIN_ID"]),
        "processes": {p.name: {"peak_rss_mb": round(p.peak_rss_mb, 1),
                               "cpu_seconds": round(p.cpu_seconds, 2),
                               "returncode": p.popen.returncode} for p in procs},
        "agent_peak_rss_mb_max": max((p.peak_rss_mb for p in agents), default=None),
        "logs": str(out / "logs"),
        # --- recorder: the bag of this run (None with --no-record) ---
        "bag": str(bag_dir) if rec is not None else None,
    }
    from lpv_core.report import write_json

    if rec is not None and analyze_bag and (bag_dir / "metadata.yaml").is_file():
        # the paper's figures from the recorded bag, beside run.json (lpv analyze)
        say("[run] analysing the bag: J from the recording and the paper's figures")
        try:
            from lpv_bringup.analyze import analyze

            ana = analyze([bag_dir], out, scenario=scenario, say=None if quiet else say)
            run["J_bag"] = ana.get("J")
            run["figures"] = ana.get("figures")
        except Exception as exc:  # the run itself is done: report, do not lose run.json
            say(f"[run] bag analysis failed: {exc}")
            run["J_bag"] = None
    write_json(out / "run.json", run)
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
    p.add_argument("--agents-per-process", type=int, default=1, dest="agents_per_process",
                   help="followers per agent process (default 1: one process each)")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="lockstep wait for a missing control before giving up [s]")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.add_argument("--no-record", dest="no_record", action="store_true",
                   help="do not record the run's topics into DIR/bag")  # --- recorder ---
    return p


def run_from_args(args) -> int:
    """Run with parsed arguments; print J_live beside J_reference and the bound."""
    run = run_network(args.scenario, args.out, timing=args.timing, period=args.period,
                      horizon=args.horizon, mode=args.gains, domain_id=args.domain_id,
                      timeout=args.timeout, quiet=args.quiet,
                      record=not getattr(args, "no_record", False),
                      agents_per_process=args.agents_per_process)
    b = run["bound"]
    lat = run["latency_ms_p99"]
    print(f"{run['scenario']} live ({run['mode']}, h = {1e3 * run['period']:g} ms, "
          f"{run['steps']} steps, {run['status']}): J_live = {run['J_live']:.6f}, "
          f"J_reference = {run['J_reference']:.6f} (rel. diff {run['J_rel_diff']:.2e}), "
          f"bound = {'n/a' if b is None else f'{b:.4f}'}; missed steps {run['missed_steps']}, "
          f"latency p99 {'n/a' if lat is None else f'{lat:.3f} ms'}; "
          f"{run['wall_seconds']:.1f} s -> {Path(args.out) / 'run.json'}")
    return 0 if run["status"] == "done" else 1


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
