"""The sweep's processes and signals, as a user meets them (subprocesses of `snake-mj sweep`):
kill -9 of the sweep leaves no process behind, SIGTERM of a `--ray local` sweep is exit 1
with one line and the rows kept, `--ray ADDRESS` with nothing there is exit 2 at once."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from snake_mj.cli import main
from snake_mj.studies.sweep.table import read_table

FORMATION = Path(__file__).resolve().parents[1] / "experiments" / "paper_formation.toml"


def write_sweep(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(f'scenario = "{FORMATION}"\n' + textwrap.dedent(body), encoding="utf-8")
    return path


def spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "snake_mj.cli", "sweep", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stat(pid: int) -> tuple[int, str, str] | None:
    """(parent pid, state, start time) of a process, None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[1]), fields[0], fields[19]


def descendants(pid: int) -> dict[int, str]:
    """Every live descendant of ``pid`` (children, grandchildren...) -> its start time."""
    children: dict[int, list[int]] = {}
    stats = {}
    for d in os.listdir("/proc"):
        if d.isdigit() and (st := _stat(int(d))) is not None and st[1] != "Z":
            stats[int(d)] = st
            children.setdefault(st[0], []).append(int(d))
    out, todo = {}, [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out[c] = stats[c][2]
            todo.append(c)
    return out


def alive(pid: int, start: str) -> bool:
    st = _stat(pid)
    return st is not None and st[1] != "Z" and st[2] == start   # the same process, not a zombie


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_kill_9_of_a_sweep_leaves_no_process(tmp_path):
    # MuJoCo runs of 60 s: each outlasts the wait below by far
    path = write_sweep(tmp_path, """
        duration = 60.0
        plants = ["mujoco"]
        [[axis]]
        key = "formation.v_d"
        values = [0.15, 0.2, 0.25]
    """)
    proc = spawn(str(path), "--out", str(tmp_path / "out"), "--workers", "2", "--quiet")
    kids: dict[int, str] = {}
    try:
        deadline = time.monotonic() + 120
        # the resource tracker, the fork server and its two workers
        while len(kids := descendants(proc.pid)) < 4:
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, kids
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 20
        while (left := [p for p, s in kids.items() if alive(p, s)]) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not left, f"outlived the killed sweep: {left}"
    finally:
        for p, s in kids.items():
            if alive(p, s):
                os.kill(p, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
        proc.stderr.close()


@pytest.mark.slow
def test_sigterm_of_a_ray_local_sweep_is_exit_1_one_line_rows_kept(tmp_path):
    pytest.importorskip("ray")
    path = write_sweep(tmp_path, """
        duration = 10.0
        plants = ["simplified"]
        [[axis]]
        key = "formation.v_d"
        range = {start = 0.15, stop = 0.25, num = 12}
    """)
    out = tmp_path / "out"
    proc = spawn(str(path), "--out", str(out), "--ray", "local", "--workers", "1", "--quiet")
    deadline = time.monotonic() + 300
    while not list((out / "rows").glob("*.parquet")):
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err                     # not -6 (SIGABRT) from Ray's handler
    ours = [line for line in err.splitlines() if line.startswith("snake-mj:")]
    assert len(ours) == 1 and "sweep interrupted (SIGTERM)" in ours[0], err
    assert "Traceback" not in err and "SIGTERM received" not in err, err   # no Ray stack dump
    kept = list((out / "rows").glob("*.parquet"))
    assert 1 <= len(kept) < 12
    assert len(read_table(out / "sweep.parquet")) == len(kept)
    assert f"holds the {len(kept)} row" in ours[0]


def test_ray_address_with_nothing_listening_is_exit_2_at_once(tmp_path, capsys):
    pytest.importorskip("ray")
    with socket.socket() as s:   # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = write_sweep(tmp_path, 'plants = ["simplified"]\n[[axis]]\nkey = "formation.v_d"\n'
                                 'values = [0.15]\n')
    out = tmp_path / "out"
    t0 = time.monotonic()
    code = main(["sweep", str(path), "--out", str(out), "--ray", f"127.0.0.1:{port}",
                 "--ray-timeout", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert f"--ray 127.0.0.1:{port}: no Ray cluster answers" in err[0] and "within 1 s" in err[0]
    assert time.monotonic() - t0 < 20
    assert not out.exists()   # nothing created
    assert main(["sweep", str(path), "--out", str(out), "--ray", "auto",
                 "--ray-timeout", "0"]) == 2
    assert "--ray-timeout = '0': allowed range is (0, 3600]" in capsys.readouterr().err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_the_documented_ray_recipe_on_loopback():
    """docs/sweeps.md *Ray*, for real (slow: it starts a Ray cluster; 18 s here, 39 s at a load
    of 8 on 2 cores): a token made with `ray get-auth-token --generate`, `ray start --head` on
    127.0.0.1 with that token (its own temp dir and ports, `--block` so that stopping it stops
    only its own processes: `ray stop` would stop every Ray on the machine), a sweep joined
    with `--ray 127.0.0.1:PORT` (each node warms its kernels first), and a driver without the
    token refused with exit 2 and Ray's own advice."""
    import shutil
    import tempfile
    pytest.importorskip("ray")
    ray = Path(sys.executable).with_name("ray")
    tmp = Path(tempfile.mkdtemp(prefix="snake_mj-ray-", dir="/tmp"))   # short: Ray's socket paths
    token = tmp / "home" / ".ray" / "auth_token"
    head = None
    try:
        (tmp / "home").mkdir()
        subprocess.run([str(ray), "get-auth-token", "--generate"], check=True, capture_output=True,
                       env={**os.environ, "HOME": str(tmp / "home")}, timeout=60)
        assert token.stat().st_size > 0
        env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
        env["RAY_AUTH_TOKEN_PATH"] = str(token)   # this machine's copy of the cluster's token
        port = _free_port()
        ports = [f"--{name}={_free_port()}" for name in (
            "node-manager-port", "object-manager-port", "dashboard-port", "dashboard-agent-listen-port",
            "dashboard-agent-grpc-port", "metrics-export-port", "runtime-env-agent-port")]
        head = subprocess.Popen([str(ray), "start", "--head", "--block", "--node-ip-address=127.0.0.1",
                                 f"--port={port}", *ports, f"--temp-dir={tmp / 'r'}", "--num-cpus=1",
                                 "--include-dashboard=false", "--disable-usage-stats"],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        path = write_sweep(tmp, 'duration = 1.0\nplants = ["simplified"]\n[[axis]]\n'
                                'key = "formation.v_d"\nvalues = [0.15]\n')
        sweep = [sys.executable, "-m", "snake_mj.cli", "sweep", str(path), "--ray", f"127.0.0.1:{port}"]
        done = subprocess.run([*sweep, "--out", str(tmp / "out")], env=env, capture_output=True,
                              text=True, timeout=240)
        assert done.returncode == 0, (done.stdout, done.stderr, head.poll())
        assert "kernels on Ray node" in done.stdout and "1 table row (1 completed)" in done.stdout
        rows = read_table(tmp / "out" / "sweep.parquet")
        assert [r["status"] for r in rows] == ["completed"]
        # a driver without the token: refused, exit 2, nothing created
        bare = {**{k: v for k, v in env.items() if k != "RAY_AUTH_TOKEN_PATH"}, "HOME": str(tmp)}
        refused = subprocess.run([*sweep, "--out", str(tmp / "out2")], env=bare, capture_output=True,
                                 text=True, timeout=120)
        assert refused.returncode == 2, (refused.stdout, refused.stderr)
        assert "Token authentication is enabled" in refused.stderr and "RAY_AUTH_TOKEN_PATH" in refused.stderr
        assert not (tmp / "out2").exists()
    finally:
        if head is not None:
            head.terminate()   # --block: the head stops its own processes
            try:
                head.communicate(timeout=90)
            except subprocess.TimeoutExpired:
                head.kill()
                head.communicate()
        for pid in [int(p) for p in os.listdir("/proc") if p.isdigit()]:   # anything of ours left
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    ours = str(tmp).encode() in f.read()
            except OSError:
                continue
            if ours and pid != os.getpid():
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(tmp, ignore_errors=True)
