"""`lpv run` ended by a signal: run.json is written and no process of the run is left.

Each test starts ``lpv run paper_example --horizon 30`` (lockstep: 6000 steps, far longer
than a test waits) in a process group of its own, waits for the plant's ready file (every
node started, the network up), then signals the runner or the plant.  The PIDs come from
the runner's own record (``logs/pids.json``, and ``processes.<name>.pids`` of run.json).

Time bounds are margins, not performance: the staged stop takes at most ~10 s
(SIGINT 5 s, SIGTERM 2 s, SIGKILL 2 s), and a node killed by its dead parent's SIGTERM
ends in well under a second on a quiet host; 10 s for the nodes to be gone and 60 s for
the runner to finish its stop are bounds a loaded host meets.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")

from lpv_bringup.run_files import RunFiles  # noqa: E402
from lpv_bringup.runner import find_executable  # noqa: E402

ROOT = Path(__file__).parents[1]
#: Bound for the network to come up (22 processes on a loaded 2-core host) [s].
READY_WITHIN = 180.0
#: Bound for the runner to stop its nodes and write run.json (its stop takes <= ~10 s) [s].
RUNNER_WITHIN = 60.0
#: Bound for every process of the run to be gone once the runner has ended [s].
GONE_WITHIN = 10.0


@pytest.fixture(autouse=True)
def _built():
    try:
        find_executable("plant_sim", "plant_sim")
    except Exception as exc:  # noqa: BLE001 - a skip reason
        pytest.skip(f"not built: {exc}")


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its reaper does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_gone(pids: list[int], within: float = GONE_WITHIN) -> list[int]:
    """The PIDs still alive after ``within`` s (polled; [] as soon as all are gone)."""
    deadline = time.monotonic() + within
    while True:
        left = [p for p in pids if _alive(p)]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.1)  # polling process state, not a synchronisation sleep


class _Run:
    """One `lpv run` in its own process group, and the PIDs of its nodes."""

    def __init__(self, out: Path, record: bool = False) -> None:
        self.files = RunFiles(out)
        cmd = [sys.executable, "-m", "lpv_core.cli", "run", "paper_example", "--out",
               str(out), "--horizon", "30", "-q", *([] if record else ["--no-record"])]
        self.log = out.parent / f"{out.name}-runner.log"
        with open(self.log, "w") as fh:
            self.p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=ROOT,
                                      stdin=subprocess.DEVNULL, start_new_session=True)
        self.pids: dict[str, list[int]] = {}

    def wait_ready(self) -> None:
        """Wait for the plant's ready file; note the PIDs the runner recorded."""
        deadline = time.monotonic() + READY_WITHIN
        while not self.files.plant_ready.is_file():
            assert self.p.poll() is None, self.log.read_text()[-3000:]
            assert time.monotonic() < deadline, "the network did not come up"
            time.sleep(0.1)  # polling a file, not a synchronisation sleep
        record = json.loads((self.files.logs / "pids.json").read_text())
        assert record["runner"] == self.p.pid
        self.pids = record["processes"]
        assert "plant_sim" in self.pids and len(self.pids) >= 3, self.pids

    def all_pids(self) -> list[int]:
        return [pid for pids in self.pids.values() for pid in pids]

    def wait_runner(self) -> int:
        try:
            return self.p.wait(timeout=RUNNER_WITHIN)
        except subprocess.TimeoutExpired:
            pytest.fail(f"lpv run still running {RUNNER_WITHIN} s after the signal")

    def cleanup(self) -> None:
        """Whatever a failed test left: the runner's group and every recorded node."""
        for pid in [self.p.pid, *self.all_pids()]:
            if _alive(pid):
                try:
                    os.killpg(pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
        if self.p.poll() is None:
            self.p.kill()
        self.p.wait()


@pytest.fixture
def live_run(tmp_path):
    runs: list[_Run] = []

    def start(record: bool = False) -> _Run:
        r = _Run(tmp_path / "run", record=record)
        runs.append(r)
        r.wait_ready()
        return r

    yield start
    for r in runs:
        r.cleanup()


def test_sigterm_to_the_runner_stops_the_run_as_ctrl_c_does(live_run):
    run = live_run()
    run.p.send_signal(signal.SIGTERM)
    code = run.wait_runner()
    assert code == 128 + signal.SIGTERM, run.log.read_text()[-3000:]
    report = json.loads(run.files.run_json.read_text())
    assert report["status"] == "interrupted"
    assert "SIGTERM" in report["reason"]
    # the runner's own record in run.json: every incarnation of every process, stopped
    recorded = [pid for p in report["processes"].values() for pid in p["pids"]]
    assert sorted(recorded) == sorted(run.all_pids())
    assert all(p["returncode"] is not None for p in report["processes"].values())
    assert _wait_gone(recorded) == []


def test_sigkill_to_the_runner_takes_its_nodes_down(live_run):
    run = live_run(record=True)  # the recorder too
    run.p.kill()
    run.p.wait()
    assert _wait_gone(run.all_pids()) == [], "nodes outlived their runner"


def test_sigkill_to_the_plant_writes_a_failed_run_json(live_run):
    run = live_run()
    (plant,) = run.pids["plant_sim"]
    os.kill(plant, signal.SIGKILL)
    code = run.wait_runner()
    assert code == 1, run.log.read_text()[-3000:]  # a failed run, not bad input (2)
    report = json.loads(run.files.run_json.read_text())
    assert report["status"] == "failed"
    assert "plant_sim" in report["reason"] and "SIGKILL" in report["reason"]
    assert report["processes"]["plant_sim"]["returncode"] == -signal.SIGKILL
    # the figures known so far: the deployment, every process's CPU and memory
    assert report["domain_id"] is not None and report["startup_seconds"] is not None
    assert report["processes"]["gain_server"]["cpu_seconds"] > 0
    assert _wait_gone(run.all_pids()) == []


def _sleeper(*args: str, ignore_term: bool = False) -> subprocess.Popen:
    code = ("import signal, sys, time\n"
            + ("signal.signal(signal.SIGTERM, signal.SIG_IGN)\n" if ignore_term else "")
            + "time.sleep(120)\n")
    return subprocess.Popen([sys.executable, "-c", code, *args])


def test_the_next_run_ends_what_a_killed_run_left(tmp_path):
    """clean_leftovers (the start of every lpv run): the old run's processes named in
    logs/pids.json end, also one that ignores SIGTERM; a PID that the kernel gave to an
    unrelated process since is left alone; a live runner refuses the folder."""
    from lpv_bringup.errors import RunError
    from lpv_bringup.processes import clean_leftovers, start_time

    out = tmp_path / "out"
    logs = out / "logs"
    logs.mkdir(parents=True)
    stubborn = _sleeper(f"report_file:={out / 'logs' / 'agent_3.json'}", ignore_term=True)
    plain = _sleeper(f"result_file:={out / 'plant.json'}")
    stranger = _sleeper("not-this-run")
    try:
        time.sleep(0.3)  # the sleepers are running their code (the SIGTERM ignored)
        (logs / "pids.json").write_text(json.dumps({  # the stranger: a PID reused since
            "runner": 1 << 22, "processes": {"agent_3": [stubborn.pid],
                                             "plant_sim": [plain.pid, stranger.pid]},
            "start_times": {str(p.pid): start_time(p.pid) - (p is stranger)
                            for p in (stubborn, plain, stranger)}}))
        left = clean_leftovers(logs, out, wait=1.0)
        assert sorted(left) == sorted([stubborn.pid, plain.pid])
        assert stubborn.wait(GONE_WITHIN) == -signal.SIGKILL
        assert plain.wait(GONE_WITHIN) == -signal.SIGTERM
        assert stranger.poll() is None  # not this run's: another start time
        runner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)",
                                   "lpv", "run", str(out)])
        try:
            (logs / "pids.json").write_text(json.dumps({"runner": runner.pid,
                                                        "processes": {}}))
            until = time.monotonic() + GONE_WITHIN  # its command line is readable
            while b"lpv" not in Path(f"/proc/{runner.pid}/cmdline").read_bytes() and \
                    time.monotonic() < until:
                time.sleep(0.05)
            with pytest.raises(RunError, match="another lpv run"):
                clean_leftovers(logs, out)
        finally:
            runner.kill()
            runner.wait()
    finally:
        for p in (stubborn, plain, stranger):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert clean_leftovers(tmp_path / "none", tmp_path) == []  # no record: nothing to do


def test_sigterm_through_the_namespaced_hosts_exits_143(monkeypatch, capsys):
    """With --hosts the netns handler turns SIGTERM into KeyboardInterrupt('SIGTERM'): the
    runner's exit code is still 128 + SIGTERM, and a Ctrl-C still 130."""
    from lpv_bringup import runner

    def interrupted(reason):
        def run(_opts):
            raise KeyboardInterrupt(reason)
        return run

    args = runner.build_parser().parse_args(["paper_example", "--out", "unused"])
    monkeypatch.setattr(runner, "run_network", interrupted("SIGTERM"))
    assert runner.run_from_args(args) == 143
    assert "interrupted (SIGTERM)" in capsys.readouterr().err
    monkeypatch.setattr(runner, "run_network", interrupted(""))
    with pytest.raises(KeyboardInterrupt):
        runner.run_from_args(args)


def test_an_exported_ros_domain_id_is_the_run_s_domain():
    """ROS users export ROS_DOMAIN_ID once per shell: lpv run uses it (so ros2 tools in
    that shell see the run); --domain-id wins; unset, a private random domain; a bad
    value is one line."""
    from lpv_bringup.errors import RunError
    from lpv_bringup.runner import run_domain

    assert run_domain(None, {"ROS_DOMAIN_ID": "42"}) == (42, "ROS_DOMAIN_ID")
    assert run_domain(7, {"ROS_DOMAIN_ID": "42"}) == (7, "--domain-id")
    domain, source = run_domain(None, {})
    assert 1 <= domain <= 101 and source.startswith("random")
    for bad in ("abc", "-1", "500"):
        with pytest.raises(RunError, match="not a domain id"):
            run_domain(None, {"ROS_DOMAIN_ID": bad})
