"""Writes stay inside --out (snake_mj.core.output_dir): a forged manifest or a linked
sub-folder leaves everything outside --out byte-identical, for every command that writes a
directory; a user's folder named like a staging directory is kept; a second command into the
same --out is refused at once; a full disk names the file."""

from __future__ import annotations

import errno
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import snake_mj
from snake_mj import cli
from snake_mj.core.output_dir import MANIFEST

ROOT = Path(__file__).resolve().parents[1]
SINGLE = ROOT / "experiments" / "paper_single.toml"
GAIT = ["gait", str(SINGLE), "--plant", "simplified", "--amplitude", "0.045", "--phase", "40",
        "--omega", "10", "--duration", "0.5", "--quiet"]


def _sweep_file(tmp: Path) -> Path:
    path = tmp / "tiny.toml"
    path.write_text(f'scenario = "{SINGLE}"\n' + textwrap.dedent("""
        duration = 0.5
        plants = ["simplified"]
        [[axis]]
        key = "formation.v_d"
        values = [0.15, 0.2]
    """), encoding="utf-8")
    return path


# the cheapest valid invocation of each command, and the sub-folders (or a file) it writes
COMMANDS = {
    "run": (lambda out, tmp: ["run", str(SINGLE), "--duration", "0.5", "--no-video", "--no-rrd",
                              "--quiet", "--out", str(out)], ["figures"]),
    "sweep": (lambda out, tmp: ["sweep", str(_sweep_file(tmp)), "--workers", "1", "--quiet",
                                "--out", str(out)], ["rows", "figures"]),
    "transfer": (lambda out, tmp: ["transfer", str(SINGLE), "--duration", "0.5", "--quiet",
                                   "--out", str(out)], ["figures"]),
    "calibrate": (lambda out, tmp: ["calibrate", str(SINGLE), "--duration", "2", "--closed-loop",
                                    "0", "--quiet", "--out", str(out)], ["figures"]),
    "gait": (lambda out, tmp: [*GAIT, "--out", str(out)], ["gait.json"]),
    "figures": (lambda out, tmp: ["figures", "--duration", "0.5", "--out", str(out)], ["data"]),
    "models": (lambda out, tmp: ["models", "--write", str(out)], ["snake"]),
}
SLOW = {"calibrate"}   # its six MuJoCo experiments take ~30 s even at 2 s each (the shortest: 1.72 s)
CASES = [pytest.param(c, sub, marks=[pytest.mark.slow] if c in SLOW else [], id=f"{c}-{sub}")
         for c, (_, subs) in COMMANDS.items() for sub in subs]
FORGED = [pytest.param(c, marks=[pytest.mark.slow] if c in SLOW else [], id=c) for c in COMMANDS]


def _snapshot(root: Path, skip: Path) -> dict[str, object]:
    """Every entry under ``root`` but ``skip`` (the --out), without following links: file
    bytes, ``<dir>`` or the link's target."""
    found = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        if d == skip:
            dirnames.clear()
            continue
        for name in dirnames + filenames:
            p = d / name
            if p == skip:
                continue
            rel = p.relative_to(root).as_posix()
            found[rel] = (f"<link {os.readlink(p)}>" if p.is_symlink() else "<dir>"
                          if p.is_dir() else p.read_bytes())
    return found


@pytest.fixture
def sentinel(tmp_path):
    """A user's folder outside --out: files at two levels."""
    s = tmp_path / "sentinel"
    (s / "inner").mkdir(parents=True)
    (s / "a.txt").write_bytes(b"user a\n")
    (s / "b.txt").write_bytes(b"user b\n")
    (s / "inner" / "c.txt").write_bytes(b"user c\n")
    return s


def _manifest(out: Path, files: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / MANIFEST).write_text(json.dumps({"snake_mj_manifest": 1, "files": files}))


@pytest.mark.parametrize("command", FORGED)
def test_a_forged_manifest_touches_nothing_outside_out(command, tmp_path, sentinel, capsys):
    argv, _ = COMMANDS[command]
    out = tmp_path / "out"
    out.mkdir()
    (out / "escape").symlink_to(sentinel / "inner")   # a link the command does not write
    forged = ["../sentinel/a.txt", str(sentinel / "b.txt"), "escape/c.txt",
              "ok/../../sentinel/a.txt", "./../sentinel/b.txt"]
    _manifest(out, forged)
    args = argv(out, tmp_path)
    before = _snapshot(tmp_path, out)
    assert cli.main(args) == 0
    assert _snapshot(tmp_path, out) == before
    assert os.readlink(out / "escape") == str(sentinel / "inner")
    err = capsys.readouterr().err
    for entry in forged[:2] + forged[3:]:
        assert f"names {entry!r}, which is not a path inside it; ignored" in err
    written = json.loads((out / MANIFEST).read_text())["files"]
    assert not [f for f in written if f in forged]


@pytest.mark.parametrize("command, sub", CASES)
def test_a_linked_subfolder_is_refused_and_force_replaces_only_the_link(command, sub, tmp_path,
                                                                        sentinel, capsys):
    argv, _ = COMMANDS[command]
    out = tmp_path / "out"
    out.mkdir()
    target = sentinel / "a.txt" if "." in sub else sentinel   # a file link for gait.json
    (out / sub).symlink_to(target)
    args = argv(out, tmp_path)
    before = _snapshot(tmp_path, out)
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert f"{sub} is a link, where this run writes" in err and "--force" in err
    assert _snapshot(tmp_path, out) == before
    # an earlier run's manifest naming a file there: --force removes the link, never the file
    _manifest(out, [f"{sub}/a.txt", f"{sub}/inner/c.txt", sub])
    assert cli.main([*args, "--force"]) == 0
    assert _snapshot(tmp_path, out) == before
    assert not (out / sub).is_symlink() and (out / sub).exists()


# -- staging directories ----------------------------------------------------------------------


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _start_time(pid: int) -> int:
    with open(f"/proc/{pid}/stat", "rb") as f:
        return int(f.read().rsplit(b")", 1)[1].split()[19])


def _staging(parent: Path, name: str, marker: dict | str | None) -> Path:
    d = parent / name
    d.mkdir()
    (d / "keep.txt").write_text("mine")
    if marker is not None:
        (d / ".snake_mj-owner").write_text(marker if isinstance(marker, str) else json.dumps(marker))
    return d


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc for start times")
def test_only_staging_folders_snake_mj_can_prove_it_made_are_removed(tmp_path):
    dead, me = _dead_pid(), os.getpid()
    users = [_staging(tmp_path, f".snake_mj-staging-out-{dead}", None),           # no marker
             _staging(tmp_path, f".snake_mj-staging-out-{dead}-x", "not json"),    # malformed
             _staging(tmp_path, ".snake_mj-staging-out-1-y", {"snake_mj_staging": 1, "pid": me,
                                                               "start": _start_time(me)})]  # live
    stale = [_staging(tmp_path, f".snake_mj-staging-out-{dead}-z",
                      {"snake_mj_staging": 1, "pid": dead, "start": 12345}),
             _staging(tmp_path, f".snake_mj-staging-out-{me}-w",      # our pid, reused: gone
                      {"snake_mj_staging": 1, "pid": me, "start": _start_time(me) - 1})]
    linked = tmp_path / f".snake_mj-staging-out-{dead}-l"
    linked.symlink_to(stale[0])
    before = {d: sorted(p.name for p in d.iterdir()) for d in users}
    assert cli.main([*GAIT, "--out", str(tmp_path / "out")]) == 0
    assert {d: sorted(p.name for p in d.iterdir()) for d in users} == before
    assert (users[0] / "keep.txt").read_text() == "mine"
    assert not any(d.exists() for d in stale)
    assert linked.is_symlink()   # never followed, never removed
    left = {p.name for p in tmp_path.iterdir()} - {d.name for d in users} - {linked.name}
    assert left == {"out"}, "a staging directory or lock file was left"


# -- one command per directory ----------------------------------------------------------------

HOLDER = """
import sys, time
from snake_mj.core.output_dir import OutputDir
out = OutputDir(sys.argv[1])
print("locked", flush=True)
time.sleep(60)
"""


def test_a_second_command_into_the_same_out_is_refused_at_once(tmp_path):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(Path(snake_mj.__file__).parents[1])}   # this code
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE,
                              text=True, env=env)
    try:
        assert holder.stdout.readline().strip() == "locked"
        t0 = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "snake_mj.cli", *GAIT, "--out", str(out)],
                             capture_output=True, text=True, env=env, timeout=120)
        assert res.returncode == 2, res.stderr
        assert res.stderr.strip().splitlines() == [
            f"snake-mj: error: {out} is in use by snake-mj (pid {holder.pid}); wait for it to "
            "end or choose another --out"]
        assert time.monotonic() - t0 < 60
        assert not out.exists()
    finally:
        holder.kill()   # killed hard: the kernel releases its lock
        holder.wait()
    assert cli.main([*GAIT, "--out", str(out)]) == 0
    assert {p.name for p in tmp_path.iterdir()} == {"out"}, "the lock file was left"


# -- a full disk ------------------------------------------------------------------------------


def test_a_write_error_without_a_file_name_names_the_file(tmp_path, monkeypatch, capsys):
    real = Path.write_text

    def full(self, *a, **k):   # as a write on a full disk: an OSError naming no file
        if self.name.startswith("gait.json"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "write_text", full)
    out = tmp_path / "out"
    assert cli.main([*GAIT, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert re.search(r"error: /\S*/\.snake_mj-staging-out-\d+-\w+/gait\.json\.part: No space "
                     r"left on device; the output directory was left as it was", err), err
    assert not out.exists()


@pytest.fixture
def tiny_fs(tmp_path):
    """A 64 KiB tmpfs (root only; skipped where mount is not permitted)."""
    d = tmp_path / "fs"
    d.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)],
                         capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"mount not permitted here ({res.stderr.decode().strip()})")
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], check=False)


def test_a_full_disk_names_the_file(tiny_fs, capsys):
    out = tiny_fs / "out"
    code = cli.main(["run", str(SINGLE), "--duration", "3", "--no-video", "--no-rrd",
                     "--no-figures", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1, err
    assert re.search(rf"error: {re.escape(str(tiny_fs))}/\S+: No space left on device", err), err
    assert not out.exists() and not list(tiny_fs.iterdir())
