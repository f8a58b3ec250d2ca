"""The temporary Prefect server of a `singer` command dies with it (issue 15): a real `singer generate` (smoke), killed
with SIGKILL once its server answers, leaves no Prefect server behind.

Processes are found in the process table (/proc): every process whose environment names this test's artifacts root
as its Prefect home is the killed command or a server it started, whichever way it was started.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="reads the process table in /proc")


def _state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[1][0]


def processes_with(marker: bytes) -> dict[int, str]:
    """pid -> command line of every live (not zombie) process whose environment contains `marker`."""
    found = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if marker in (d / "environ").read_bytes().split(b"\0") and _state(int(d.name)) != "Z":
                found[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # gone meanwhile, or not ours to read
            continue
    return found


def listening_ports(pid: int) -> set[int]:
    """The TCP ports `pid` listens on (its socket inodes matched against /proc/net/tcp's LISTEN rows)."""
    try:
        inodes = {os.readlink(f"/proc/{pid}/fd/{fd}")[8:-1] for fd in os.listdir(f"/proc/{pid}/fd")
                  if os.readlink(f"/proc/{pid}/fd/{fd}").startswith("socket:[")}
    except OSError:
        return set()
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for row in Path(table).read_text().splitlines()[1:]:
            cols = row.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def answers(port: int) -> bool:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


def test_singer_killed_with_sigkill_leaves_no_prefect_server(tmp_path):
    art = tmp_path / "art"
    marker = f"PREFECT_HOME={art / 'prefect'}".encode()
    # A fresh shell's environment: no Prefect server configured (not the test session's), the artifacts root decides.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "MLFLOW_", "SINGER_"))}
    env |= {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    log = open(tmp_path / "singer.out", "w+")
    singer = subprocess.Popen([sys.executable, "-m", "flows.cli", "generate", "experiment=smoke", f"paths.artifacts={art}"],
                              cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    servers: dict[int, str] = {}
    try:
        deadline = time.time() + 300
        while not servers and time.time() < deadline and singer.poll() is None:
            servers = {pid: cmd for pid, cmd in processes_with(marker).items()
                       if pid != singer.pid and any(answers(p) for p in listening_ports(pid))}
            time.sleep(0.5)
        log.seek(0)
        assert servers, f"no Prefect server of singer generate answered (exit status {singer.poll()}):\n{log.read()}"
        assert singer.poll() is None  # killed mid-run, as in the issue
        singer.send_signal(signal.SIGKILL)
        singer.wait(30)

        deadline = time.time() + 60  # the server's graceful shutdown is bounded (tasks.lifetime.die_with)
        while (left := processes_with(marker)) and time.time() < deadline:
            time.sleep(0.5)
        assert not left, f"left running after singer was killed: {left}"
    finally:
        if singer.poll() is None:
            singer.kill()
            singer.wait(30)
        for pid in processes_with(marker):  # do not leak a server past a failed assertion
            os.kill(pid, signal.SIGKILL)
        log.close()


def test_stopping_the_ui_servers_kills_a_group_that_ignores_sigterm():
    """`singer ui`'s stop: a server whose graceful shutdown hangs (here: a leader and a helper that ignore SIGTERM) is
    SIGKILLed after the grace period, helper included, and the leader is reaped."""
    from flows.servers import stop

    ignore = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(120)"
    leader = subprocess.Popen([sys.executable, "-c", f"import subprocess, sys; subprocess.Popen([sys.executable, '-c', "
                               f"{ignore!r}]); {ignore}"], start_new_session=True)
    time.sleep(1.0)  # both have set their handlers
    members = [int(d.name) for d in Path("/proc").iterdir() if d.name.isdigit() and _pgid(int(d.name)) == leader.pid]
    assert len(members) == 2, members
    t0 = time.monotonic()
    stop({"pids": {"server": leader.pid}}, grace_s=1.0)
    assert 1.0 <= time.monotonic() - t0 < 10
    assert all(_pgid(p) != leader.pid or _state(p) == "Z" for p in members)  # leader and helper gone


def _pgid(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[1].split()[2])
    except (OSError, IndexError, ValueError):
        return None
