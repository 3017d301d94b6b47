"""`lpv run` on any host: a stop is never lost, a run kills only its own, exit codes, HOME.

- A SIGTERM or SIGINT that arrives while a module is imported (numpy's and scipy's
  extension modules initialise for a while) is recorded and raised once the import is
  done: raised inside it, the exception is swallowed or becomes an ImportError.  The import
  that swallows it is simulated by a module that signals itself and catches everything.
- A stale ``logs/pids.json`` kills only the processes it names with their start times.
- A run whose plant or recorder is killed mid-run fails with exit 1 (not bad input's 2),
  and run.json's ``process_events`` names the process and the signal.
- A run writes nothing in HOME (ROS's logs and matplotlib's cache stay in OUT/logs), nor
  do ``lpv synth``, ``lpv simulate`` and ``lpv analyze`` (matplotlib's in their OUT/logs).

Waits are bounds a loaded host meets, not performance figures.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
#: Bound for a child to finish what it was told [s].
WITHIN = 120.0
#: Bound for the network to come up (22 processes on a loaded 2-core host) [s].
READY_WITHIN = 180.0

#: A module whose import signals its own process and then behaves like an extension
#: module's initialisation: it swallows what is raised in it, or turns it into ImportError.
_SWALLOWING = """
import os, signal
try:
    os.kill(os.getpid(), signal.{sig})  # its handler runs here, inside the import
    for _ in range(200000):
        pass
except BaseException as exc:
    if {as_import_error}:
        raise ImportError("initialization failed") from None
"""

#: The script run in a child: the runner's handler installed, the module above imported,
#: then the child waits for the stop (it prints how it ended).
_CHILD = """
import signal, sys, time
from lpv_bringup import runner
handler = runner._OnStop()
signal.signal(signal.SIGTERM, handler)
signal.signal(signal.SIGINT, handler)
sys.path.insert(0, sys.argv[1])
try:
    import swallowing  # noqa: F401
    deadline = time.monotonic() + {within}
    while time.monotonic() < deadline:
        time.sleep(0.01)  # waiting for the deferred stop, not a synchronisation sleep
    print("NOT STOPPED")
except runner.Terminated:
    print("STOPPED SIGTERM")
except KeyboardInterrupt:
    print("STOPPED SIGINT")
except ImportError as exc:
    print("IMPORT ERROR", exc)
"""


def _env(**extra: str) -> dict:
    env = {**os.environ, **extra}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "lpv_core"), env.get("PYTHONPATH", "")])
    return env


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("as_import_error", [False, True], ids=["swallowed", "import_error"])
def test_a_stop_during_an_import_is_raised_once_the_import_is_done(tmp_path, sig,
                                                                   as_import_error):
    pytest.importorskip("lpv_bringup.runner")
    (tmp_path / "swallowing.py").write_text(
        _SWALLOWING.format(sig=sig, as_import_error=as_import_error))
    out = subprocess.run([sys.executable, "-c", _CHILD.format(within=WITHIN), str(tmp_path)],
                         capture_output=True, text=True, timeout=WITHIN + 60, env=_env())
    assert out.stdout.strip() == f"STOPPED {sig}", out.stdout + out.stderr[-2000:]


def test_ctrl_c_handed_over_to_a_command_is_not_raised_inside_an_import(tmp_path):
    """stop_request.hand_over's SIGINT (every `lpv` verb): KeyboardInterrupt after the import."""
    (tmp_path / "swallowing.py").write_text(
        _SWALLOWING.format(sig="SIGINT", as_import_error=True))
    code = textwrap.dedent(f"""
        import signal, sys, time
        from lpv_core import stop_request
        stop_request.listen()
        stop_request.hand_over()
        sys.path.insert(0, sys.argv[1])
        try:
            import swallowing  # noqa: F401
            deadline = time.monotonic() + {WITHIN}
            while time.monotonic() < deadline:
                time.sleep(0.01)  # waiting for the deferred stop
            print("NOT STOPPED")
        except KeyboardInterrupt:
            print("STOPPED")
        except ImportError as exc:
            print("IMPORT ERROR", exc)
        """)
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                         text=True, timeout=WITHIN + 60, env=_env())
    assert out.stdout.strip() == "STOPPED", out.stdout + out.stderr[-2000:]


def test_outside_an_import_the_stop_is_raised_at_once():
    """in_import tells an import's frames from others (the handler raises at once then)."""
    import signal as _signal

    from lpv_core import stop_request

    frames = []
    old = _signal.signal(_signal.SIGUSR1, lambda s, f: frames.append(f))
    try:
        _signal.raise_signal(_signal.SIGUSR1)
    finally:
        _signal.signal(_signal.SIGUSR1, old)
    assert frames and not stop_request.in_import(frames[0])


# ------------------------------------------------------------------ the live runs
def _built() -> None:
    pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
    from lpv_bringup.runner import find_executable

    try:
        find_executable("plant_sim", "plant_sim")
    except Exception as exc:  # noqa: BLE001 - a skip reason
        pytest.skip(f"not built: {exc}")


def _lpv() -> list[str]:
    """The installed `lpv` command (its first line listens for signals), else the module."""
    exe = Path(sys.executable).with_name("lpv")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "lpv_core.cli"]


def _spawn(out: Path, *extra: str, env: dict | None = None) -> tuple[subprocess.Popen, Path]:
    log = out.parent / f"{out.name}-runner.log"
    with open(log, "w") as fh:
        p = subprocess.Popen([*_lpv(), "run", "paper_example", "--out", str(out), "-q",
                              *extra], stdout=fh, stderr=subprocess.STDOUT, cwd=ROOT,
                             stdin=subprocess.DEVNULL, start_new_session=True,
                             env=env or os.environ.copy())
    return p, log


def _wait_for(path: Path, p: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + READY_WITHIN
    while not path.exists():
        assert p.poll() is None, log.read_text()[-3000:]
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.02)  # polling a file, not a synchronisation sleep


def _finish(p: subprocess.Popen) -> int:
    try:
        return p.wait(timeout=WITHIN)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        pytest.fail(f"lpv run still running {WITHIN} s after the signal")


def _pids(out: Path) -> list[int]:
    try:
        record = json.loads((out / "logs" / "pids.json").read_text())
    except (OSError, ValueError):
        return []
    return [q for v in record.get("processes", {}).values() for q in v]


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_sigterm_at_any_moment_of_the_start_up_stops_the_run(tmp_path):
    """SIGTERM right after the spawn, once the folder exists (the schedule and scipy load),
    once nodes start, once the network is ready: interrupted every time, never DONE."""
    _built()
    moments = [None, "logs", "logs/pids.json", "logs/plant.ready"]
    for k, moment in enumerate(moments):
        out = tmp_path / f"run{k}"
        p, log = _spawn(out, "--horizon", "30", "--no-record")
        try:
            if moment is not None:
                _wait_for(out / moment, p, log)
            p.send_signal(signal.SIGTERM)
            code = _finish(p)
        finally:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        text = log.read_text()
        # killed by SIGTERM's default action before the run began, else the runner's 143
        assert code in (128 + signal.SIGTERM, -signal.SIGTERM), (moment, code, text[-3000:])
        assert "DONE" not in text and "unexpected" not in text, (moment, text[-3000:])
        if (out / "run.json").is_file():
            assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
        deadline = time.monotonic() + 10.0  # the nodes die with their runner
        while any(_alive(q) for q in _pids(out)) and time.monotonic() < deadline:
            time.sleep(0.1)  # polling process state
        assert not any(_alive(q) for q in _pids(out)), moment


@pytest.mark.parametrize("victim", ["plant_sim", "recorder"])
def test_a_node_killed_mid_run_is_a_failed_run_exit_1(tmp_path, victim):
    _built()
    out = tmp_path / "run"
    p, log = _spawn(out, "--horizon", "30")
    try:
        _wait_for(out / "logs" / "plant.ready", p, log)
        record = json.loads((out / "logs" / "pids.json").read_text())
        (pid,) = record["processes"][victim]
        os.kill(pid, signal.SIGKILL)
        code = _finish(p)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    text = log.read_text()
    assert code == 1, text[-3000:]
    assert "lpv: error" not in text and "FAILED" in text, text[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "failed"
    assert victim in run["reason"] and "SIGKILL" in run["reason"], run["reason"]
    (ev,) = [e for e in run["process_events"] if e["name"] == victim]
    assert ev["code"] == -signal.SIGKILL and ev["signal"] == "SIGKILL"
    assert ev["action"] == "ended the run"


def _empty_home(tmp_path: Path) -> tuple[Path, dict]:
    """An empty HOME and an environment with no XDG_*, ROS log or matplotlib folder set."""
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("XDG_") and k not in ("ROS_LOG_DIR", "ROS_HOME", "MPLCONFIGDIR")}
    env["HOME"] = str(home)
    return home, env


def _verb(env: dict, *args: str) -> None:
    p = subprocess.run([*_lpv(), *args, "-q"], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=WITHIN, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, (args, p.stdout[-2000:], p.stderr[-2000:])


def test_a_run_writes_nothing_in_home(tmp_path):
    """ROS's logs in OUT/logs/ros, matplotlib's cache in OUT/logs/matplotlib (the bag's
    figures are drawn by the runner); `lpv analyze` of the bag keeps its own in its OUT."""
    _built()
    home, env = _empty_home(tmp_path)
    out = tmp_path / "run"
    p, log = _spawn(out, "--horizon", "0.2", env=env)
    code = _finish(p)
    assert code == 0, log.read_text()[-3000:]
    assert list(home.rglob("*")) == []
    assert list((out / "logs" / "ros").glob("*.log"))
    assert (out / "run.json").is_file() and (out / "logs" / "matplotlib").is_dir()
    analysis = tmp_path / "analysis"
    _verb(env, "analyze", str(out / "bag"), "--out", str(analysis))
    assert list(home.rglob("*")) == []
    assert (analysis / "analysis.json").is_file()
    assert (analysis / "logs" / "matplotlib").is_dir()


def test_the_core_verbs_write_nothing_in_home(tmp_path):
    """`lpv synth` and `lpv simulate` draw their figures with matplotlib's config and cache
    in OUT/logs/matplotlib (no ROS needed); a user's own MPLCONFIGDIR is kept."""
    home, env = _empty_home(tmp_path)
    synth, sim = tmp_path / "synth", tmp_path / "sim"
    _verb(env, "synth", "small_ring", "--out", str(synth))
    assert list(home.rglob("*")) == []
    assert (synth / "gain_schedule.png").is_file() and (synth / "logs" / "matplotlib").is_dir()
    mine = tmp_path / "mine"
    _verb({**env, "MPLCONFIGDIR": str(mine)}, "simulate", "--schedule",
          str(synth / "schedule.json"), "--out", str(sim))
    assert list(home.rglob("*")) == []
    assert mine.is_dir() and not (sim / "logs").exists()
    assert (sim / "simulation.json").is_file()


# ------------------------------------------------------------------ stale pids.json
def _sleeper(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)", *args])


def _started(pid: int) -> int:
    from lpv_bringup.processes import start_time

    deadline = time.monotonic() + WITHIN
    while (t := start_time(pid)) is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    return t


def test_a_stale_pids_json_ends_only_the_processes_it_recorded(tmp_path):
    """OUT = W/o must never touch a process of W/o2 (a path prefix of its command line),
    nor one with a recorded PID but another start time, nor one without a start time;
    the folder's own leftover (PID and start time as recorded) still ends."""
    pytest.importorskip("lpv_bringup.processes")
    from lpv_bringup.processes import clean_leftovers

    out = tmp_path / "o"
    logs = out / "logs"
    logs.mkdir(parents=True)
    neighbour = _sleeper(f"result_file:={tmp_path / 'o2' / 'run' / 'plant.json'}")
    reused = _sleeper(f"result_file:={out / 'plant.json'}")  # the PID the kernel reused
    unstamped = _sleeper(f"result_file:={out / 'plant.json'}")
    own = _sleeper(f"result_file:={out / 'plant.json'}")
    procs = (neighbour, reused, unstamped, own)
    try:
        starts = {str(neighbour.pid): _started(neighbour.pid) + 1,
                  str(reused.pid): _started(reused.pid) - 1, str(own.pid): _started(own.pid)}
        (logs / "pids.json").write_text(json.dumps({
            "runner": 1 << 22, "runner_start": 1,
            "processes": {"plant_sim": [neighbour.pid, reused.pid, unstamped.pid, own.pid]},
            "start_times": starts}))
        left = clean_leftovers(logs, out, wait=1.0)
        assert left == [own.pid]
        assert own.wait(WITHIN) == -signal.SIGTERM
        assert all(p.poll() is None for p in (neighbour, reused, unstamped))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_a_live_runner_of_the_folder_refuses_it_and_a_reused_pid_does_not(tmp_path):
    pytest.importorskip("lpv_bringup.processes")
    from lpv_bringup.errors import RunError
    from lpv_bringup.processes import clean_leftovers

    logs = tmp_path / "logs"
    logs.mkdir()
    runner = _sleeper("lpv", "run", str(tmp_path))
    try:
        t = _started(runner.pid)
        (logs / "pids.json").write_text(json.dumps(
            {"runner": runner.pid, "runner_start": t, "processes": {}}))
        with pytest.raises(RunError, match="another lpv run"):
            clean_leftovers(logs, tmp_path)
        (logs / "pids.json").write_text(json.dumps(
            {"runner": runner.pid, "runner_start": t - 1, "processes": {}}))
        assert clean_leftovers(logs, tmp_path) == []  # the PID is another process's now
    finally:
        runner.kill()
        runner.wait()


def test_a_verb_in_process_leaves_mplconfigdir_as_it_found_it(tmp_path, monkeypatch):
    """`lpv_core.cli.main` sets MPLCONFIGDIR for the verb only: a later verb or a child
    process of the same Python never inherits another verb's folder."""
    from lpv_core.cli import main

    monkeypatch.delenv("MPLCONFIGDIR", raising=False)
    assert main(["synth", "ring_chain:2", "--out", str(tmp_path / "a"), "-q"]) == 0
    assert "MPLCONFIGDIR" not in os.environ
    monkeypatch.setenv("MPLCONFIGDIR", str(tmp_path / "mine"))
    assert main(["synth", "ring_chain:2", "--out", str(tmp_path / "b"), "-q"]) == 0
    assert os.environ["MPLCONFIGDIR"] == str(tmp_path / "mine")
