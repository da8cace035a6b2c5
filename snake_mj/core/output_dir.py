"""Writing a run's files without losing anyone's data: the output directory policy.

A command writes its files into a staging directory beside ``--out`` and moves them into place
only at the end (:class:`OutputDir`), with a manifest (``manifest.json``) that names every file
it wrote. So:

- a user's files are never removed or overwritten: a file the new run would write that the
  directory's manifest does not name is refused before anything runs (exit 2 naming the file;
  ``force=True``, the CLI's ``--force``, replaces it);
- a later run into the same directory replaces the earlier run's files (those its manifest
  names) and nothing else; the other files of the directory are left as they are;
- nothing outside ``--out`` is ever touched: a manifest entry that is not a plain relative
  path inside it (``../x``, ``/etc/x``, ``a/./b``) is ignored with a warning, and files are
  removed and moved in by walking down from ``--out`` one real directory at a time, never
  through a link (an entry under a link is left alone; an emptied folder is removed only
  inside ``--out``);
- a link where the run writes a file or a folder (``figures/`` a link to elsewhere) is a clash
  like a user's file: exit 2 naming it; ``force=True`` replaces the link itself (unlinks it),
  never what it points at. A folder that a command writes into directly, not through the
  staging directory (the sweep's ``rows/``), goes through the same check
  (:meth:`OutputDir.subdir`);
- one command at a time per directory: a lock (an ``flock`` on ``.snake_mj-lock-<name>``
  beside ``--out``, or inside it where the folder beside is not writable; removed when the
  command ends, released by the kernel if the process is killed) is taken when
  :class:`OutputDir` is made, and a second command exits 2 at once ("DIR is in use by
  snake-mj (pid N)"); OutputDirs of one process for one directory share it;
- until the new run's files are moved into place (with termination signals held off for
  those few renames), the earlier run is intact: a run that dies before that, or fails before
  it has recorded anything, leaves it as it was. A staging directory holds a marker with its
  owner's pid and process start time; the next command beside it removes one whose owner no
  longer exists, and never a folder without a valid marker (a user's, whatever its name);
- a run that failed with a record (divergence, an exception, an interrupt) is written like
  any other (snake_mj.studies.run), its metrics saying ``completed: false`` and why, and the
  traceback of an exception goes to ``error.log``.

Every file is also written under a temporary name and renamed, so a reader never sees half a
file. An OSError that names no file (a write on a full disk) gets one from the frames that
raised it (:func:`file_of`), so the CLI's message names it.
"""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import re
import shutil
import signal
import stat
import sys
import tempfile
import threading
import time
import weakref
from collections.abc import Iterable
from pathlib import Path

from snake_mj.core import config as cfg

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
ERROR_LOG = "error.log"
_STAGING = ".snake_mj-staging-"
_OWNER = ".snake_mj-owner"
"""Marker file in a staging directory: ``{"snake_mj_staging": 1, "pid": N, "start": T}``."""
_LOCK = ".snake_mj-lock-"
_LOCK_TEXT = re.compile(rb"snake_mj lock pid (\d+)\n")
_HELD = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)


def _plain(name: object) -> bool:
    """Whether a manifest entry is a path snake_mj could have written: relative, of plain
    parts (no empty part, no ``.`` or ``..``), so strictly inside the directory."""
    return (isinstance(name, str) and bool(name) and "\0" not in name
            and all(p not in ("", ".", "..") for p in name.split("/")))


def _read_manifest(path: Path, label: str) -> list[str] | None:
    """The files the manifest at ``path`` names (entries that are not plain paths inside its
    directory are left out, with a warning); None when there is none; raises ConfigError for a
    manifest.json that snake_mj did not write (a user's file, a link)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as f:
            data = json.loads(f.read().decode("utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, UnicodeDecodeError):
        data = None
    if not (isinstance(data, dict) and data.get("snake_mj_manifest") == 1
            and isinstance(data.get("files"), list)):
        raise cfg.ConfigError(f"{label}: {MANIFEST} exists and was not written by "
                              "snake_mj; choose another --out")
    files = []
    for f in data["files"]:
        if _plain(f) and f != MANIFEST:
            files.append(f)
        else:
            log.warning("%s: %s names %r, which is not a path inside it; ignored (nothing "
                        "outside it is touched)", label, MANIFEST, f)
    return files


def _kind(path: Path) -> str | None:
    """"link", "dir", "file" (anything else) or None (nothing there), never following a link."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None
    return "link" if stat.S_ISLNK(mode) else "dir" if stat.S_ISDIR(mode) else "file"


class OutputDir:
    """One run's output directory, written through a staging directory (module docstring).

    Usage::

        out = OutputDir(path, planned=["metrics.json", "figures/heading.png"])   # checks only
        with out as stage:                # a fresh directory beside ``path``
            ...write files under stage...
            out.commit(["metrics.json", ...], completed=True)   # paths relative to stage

    Leaving the block without :meth:`commit` (an exception, an interrupt) removes the staging
    directory and leaves ``path`` as it was. Making it takes the directory's lock; leaving
    the block (or the object's end, if it is never entered) releases it.
    """

    def __init__(self, path: str | Path, *, planned: Iterable[str] = (), force: bool = False,
                 flag: str = "--out"):
        self.path = Path(path)
        self.label = f"{flag} {self.path}"   # how messages name it: the command's option
        if self.path.exists() and not self.path.is_dir():
            raise cfg.ConfigError(f"{self.label}: exists and is not a directory")
        for part in self.path.parents:
            if part.exists():
                if not part.is_dir():
                    raise cfg.ConfigError(f"{self.label}: {part} is not a directory")
                if not os.access(part, os.W_OK | os.X_OK):
                    raise cfg.ConfigError(f"{self.label}: {part} is not writable")
                break
        _ROOTS.add(os.path.abspath(self.path))
        self._release = weakref.finalize(self, _unlock, _lock(self.path, self.label))
        self.force = force
        self._stage: Path | None = None
        try:
            self.previous = _read_manifest(self.path / MANIFEST, self.label) if self.path.is_dir() else None
            self.check(planned)
        except BaseException:
            self._release()
            raise

    def check(self, names: Iterable[str]) -> None:
        """Refuse (ConfigError) to write over a file that is not the earlier run's, or where
        a link is (unless ``force``, which replaces the link)."""
        ours = set(self.previous or ())
        for name in [*names, ERROR_LOG]:
            parts = name.split("/")
            for i in range(1, len(parts)):
                if self._clash("/".join(parts[:i]), "directory") != "dir":
                    break   # nothing below it yet (or a link that force replaces)
            else:
                if self._clash(name, "file") == "file" and name not in ours and not self.force:
                    raise cfg.ConfigError(f"{self.label}: {name} exists and is not a file of "
                                          "an earlier snake_mj run (not in its manifest); move it, "
                                          "choose another --out, or pass --force to replace it")

    def _clash(self, rel: str, writes: str) -> str | None:
        """What stands at ``rel`` (:func:`_kind`), once what a run that writes a ``writes``
        ("file" or "directory") there cannot replace is refused (ConfigError): the other kind
        (no --force for it: a rename cannot fix it), and a link unless ``force`` (which
        replaces the link, never what it points at)."""
        kind = _kind(self.path / rel)
        other = "file" if writes == "directory" else "directory"
        if kind == ("file" if other == "file" else "dir"):
            raise cfg.ConfigError(f"{self.label}: {rel} is a {other}, where this run writes a "
                                  f"{writes}; move it or choose another --out")
        if kind == "link" and not self.force:
            raise cfg.ConfigError(f"{self.label}: {rel} is a link, where this run writes a "
                                  f"{writes}; move it, choose another --out, or pass --force to "
                                  "replace the link (never what it points at)")
        return kind

    def subdir(self, name: str) -> Path:
        """``path/name``, a folder the command writes into directly (not through staging, as
        the sweep's ``rows/``), checked by the same policy before the caller makes or uses it:
        a file there is a ConfigError, and a link one too unless ``force``, which removes the
        link (never what it points at)."""
        parts = name.split("/")
        for i in range(1, len(parts) + 1):
            self._clash("/".join(parts[:i]), "directory")
        if self.path.is_dir():
            fd = _open_root(self.path)
            try:
                os.close(_walk(fd, parts, create=False, replace_links=self.force, top=self.label))
            except FileNotFoundError:
                pass   # not there (yet, or any more: the link was removed)
            finally:
                os.close(fd)
        return self.path / name

    # -- staging ----------------------------------------------------------------------------

    def __enter__(self) -> Path:
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            _remove_stale_staging(parent)
            self._stage = Path(tempfile.mkdtemp(prefix=f"{_STAGING}{self.path.name}-{os.getpid()}-",
                                                dir=parent))
            _ROOTS.add(os.path.abspath(self._stage))
            write_json({"snake_mj_staging": 1, "pid": os.getpid(), "start": _start_time(os.getpid())},
                       self._stage / _OWNER)
        except OSError as exc:
            raise cfg.ConfigError(f"{self.label}: cannot write there ({exc.strerror or exc})") from None
        return self._stage

    def __exit__(self, *exc) -> None:
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        self._release()

    def commit(self, files: Iterable[str], *, keep: Iterable[str] = (), **info) -> list[Path]:
        """Move the staged ``files`` (relative paths) into place, remove the earlier run's
        files that this run neither wrote nor ``keep``s (files of the earlier run it re-used,
        named in the new manifest too), write the manifest; return the final paths.
        A termination signal that arrives meanwhile (or arrived just before, its handler not
        yet run) is absorbed: the renames complete and the command ends as it would have."""
        files = [str(f) for f in files]
        keep = [str(f) for f in keep if str(f) in (self.previous or ()) and str(f) not in files]
        self.check(files)
        stage = self._stage
        held = _hold_signals()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            root = _open_root(self.path)
            try:
                for name in self.previous or ():
                    if name not in files and name not in keep:
                        _remove(root, name)
                for name in files:
                    *dirs, base = name.split("/")
                    fd = _walk(root, dirs, create=True, replace_links=self.force, top=self.label)
                    try:
                        os.replace(stage / name, base, dst_dir_fd=fd)
                    finally:
                        os.close(fd)
            finally:
                os.close(root)
            manifest = {"snake_mj_manifest": 1, "files": files + keep, "written": time.strftime(
                "%Y-%m-%dT%H:%M:%S%z"), "command": sys.argv[1:], **info}
            write_json(manifest, stage / MANIFEST)
            os.replace(stage / MANIFEST, self.path / MANIFEST)
        finally:
            for sig, handler in held.items():
                signal.signal(sig, handler)
        return [self.path / f for f in files + keep]


# -- walking inside --out, never through a link --------------------------------------------------


def _open_root(path: Path) -> int:
    return os.open(path, os.O_RDONLY | os.O_DIRECTORY | getattr(os, "O_CLOEXEC", 0))


def _walk(root: int, parts: list[str], *, create: bool, replace_links: bool, top: str) -> int:
    """A new descriptor of the directory ``parts`` below ``root``, opened one component at a
    time without following a link; ``create`` makes missing ones; ``replace_links`` unlinks a
    link found on the way (and makes a directory there). A link (otherwise) or a file on the
    way is a ConfigError; a missing part (without ``create``) FileNotFoundError."""
    fd = os.dup(root)
    for i, part in enumerate(parts):
        try:
            if create:
                try:
                    os.mkdir(part, dir_fd=fd)
                except FileExistsError:
                    pass
            try:
                nfd = os.open(part, _DIR_FLAGS, dir_fd=fd)
            except OSError as exc:
                if exc.errno not in (errno.ELOOP, errno.ENOTDIR):
                    raise
                rel = "/".join(parts[:i + 1])
                if not stat.S_ISLNK(os.stat(part, dir_fd=fd, follow_symlinks=False).st_mode):
                    raise cfg.ConfigError(f"{top}: {rel} is a file, where this run writes a "
                                          "directory; move it or choose another --out") from None
                if not replace_links:
                    raise cfg.ConfigError(f"{top}: {rel} is a link, where this run writes "
                                          "a directory; move it, choose another --out, or pass "
                                          "--force to replace the link") from None
                os.unlink(part, dir_fd=fd)   # the link, never what it points at
                if not create:
                    raise FileNotFoundError(errno.ENOENT, "removed the link", rel) from None
                os.mkdir(part, dir_fd=fd)
                nfd = os.open(part, _DIR_FLAGS, dir_fd=fd)
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)
        fd = nfd
    return fd


def _remove(root: int, name: str) -> None:
    """Remove the earlier run's regular file ``name`` below ``root`` and the folders that
    leaves empty (below ``root``); nothing when a part of the way is not a real directory
    (a link, a file) or the file is not a regular file."""
    *dirs, base = name.split("/")
    fds = [os.dup(root)]
    try:
        for part in dirs:
            try:
                fds.append(os.open(part, _DIR_FLAGS, dir_fd=fds[-1]))
            except OSError:
                return   # gone, a link or a file: nothing of ours down there
        try:
            if not stat.S_ISREG(os.stat(base, dir_fd=fds[-1], follow_symlinks=False).st_mode):
                return
            os.unlink(base, dir_fd=fds[-1])
        except FileNotFoundError:
            pass
        for i in range(len(dirs) - 1, -1, -1):
            try:
                os.rmdir(dirs[i], dir_fd=fds[i])
            except OSError:
                return
    finally:
        for fd in fds:
            os.close(fd)


# -- one command per directory ----------------------------------------------------------------

_LOCKS: dict[str, list] = {}
"""Locks this process holds: key -> [fd, count, ours, lock file] (a command that makes several
OutputDirs for one directory, as a sweep and its contact sheet, holds it once)."""
_LOCKS_MUTEX = threading.Lock()


def _lock_path(out: Path) -> Path:
    real = Path(os.path.realpath(out))
    return real.parent / f"{_LOCK}{real.name}"


def _lock(out: Path, label: str) -> str:
    """Take the lock of ``out`` (module docstring); return its key for :func:`_unlock`."""
    path = _lock_path(out)
    key = str(path)
    with _LOCKS_MUTEX:
        if key in _LOCKS:
            _LOCKS[key][1] += 1
            return key
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, ours = _take(path, out, label)
        except OSError as exc:
            if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS) and out.is_dir():
                path = Path(os.path.realpath(out)) / path.name   # beside is not writable: inside
                fd, ours = _take(path, out, label)
            else:
                raise cfg.ConfigError(f"{label}: cannot lock it ({path}: "
                                      f"{exc.strerror or exc})") from None
        _LOCKS[key] = [fd, 1, ours, path]
        return key


def _take(path: Path, out: Path, label: str) -> tuple[int, bool]:
    for _ in range(100):   # the file may be removed by its holder between open and lock
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            found = _LOCK_TEXT.fullmatch(os.pread(fd, 64, 0))
            os.close(fd)
            raise cfg.ConfigError(f"{out} is in use by snake-mj (pid "
                                  f"{found.group(1).decode() if found else '?'}); wait for it to "
                                  "end or choose another --out") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            now = os.stat(path, follow_symlinks=False)
        except FileNotFoundError:
            now = None
        held = os.fstat(fd)
        if now is None or (now.st_dev, now.st_ino) != (held.st_dev, held.st_ino):
            os.close(fd)
            continue
        text = os.pread(fd, 64, 0)
        ours = not text or _LOCK_TEXT.fullmatch(text) is not None   # else a user's file: kept
        if ours:
            mine = f"snake_mj lock pid {os.getpid()}\n".encode()
            try:
                os.pwrite(fd, mine, 0)
                os.ftruncate(fd, len(mine))
            except OSError:
                pass   # a full disk: the lock holds without the pid
        return fd, ours
    raise cfg.ConfigError(f"{label}: cannot lock it ({path} keeps changing)")


def _unlock(key: str) -> None:
    with _LOCKS_MUTEX:
        entry = _LOCKS.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] > 0:
            return
        del _LOCKS[key]
    fd, _, ours, path = entry
    try:
        if ours:
            try:
                now = os.stat(path, follow_symlinks=False)
                held = os.fstat(fd)
                if (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
                    os.unlink(path)   # while still locked: a waiter sees it gone and retries
            except OSError:
                pass
        fcntl.flock(fd, fcntl.LOCK_UN)   # explicitly: a forked worker may share the descriptor
    finally:
        os.close(fd)


# -- staging directories ----------------------------------------------------------------------


def _start_time(pid: int) -> int | None:
    """The start time of process ``pid`` (clock ticks since boot, /proc/<pid>/stat field
    22), or None where /proc does not give it."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return int(f.read().rsplit(b")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def _owner_gone(marker: Path) -> bool:
    """Whether the staging marker ``marker`` is well-formed and its process (pid and start
    time) no longer exists; False for anything else (no marker, a link, a user's file)."""
    try:
        if not stat.S_ISREG(os.lstat(marker).st_mode):
            return False
        data = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    if not (isinstance(data, dict) and data.get("snake_mj_staging") == 1):
        return False
    pid, start = data.get("pid"), data.get("start")
    if not (type(pid) is int and pid > 0 and (start is None or type(start) is int)):
        return False
    if start is not None and os.path.isdir("/proc/self"):
        return _start_time(pid) != start   # gone, or the pid is another process's now
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _remove_stale_staging(parent: Path) -> None:
    """Staging directories left by a snake_mj process that no longer exists (killed hard):
    only real directories whose marker proves it (:func:`_owner_gone`)."""
    for d in parent.glob(f"{_STAGING}*"):
        if _kind(d) == "dir" and _owner_gone(d / _OWNER):
            shutil.rmtree(d, ignore_errors=True)


# -- signals and errors -----------------------------------------------------------------------


def _hold_signals() -> dict:
    """Replace the handlers of SIGINT, SIGTERM and SIGHUP by ones that do nothing; return the
    old ones. Python runs a handler between bytecodes, looking it up then, so this also
    absorbs a signal that came in just before (blocking it at the OS level would not)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, lambda signum, frame: None) for sig in _HELD}


_ROOTS: set[str] = set()
"""The output and staging directories of this process (absolute): where :func:`file_of` looks."""


def file_of(exc: BaseException) -> str | None:
    """The file an OSError was about when it names none (a ``write`` on a full disk: Python,
    numpy, pyarrow raise it without a file name): the innermost frame of its traceback that
    holds a path (a str, a PathLike, or a file object's ``name``) inside an output or staging
    directory of this process; None when none is found."""
    if getattr(exc, "filename", None):
        return str(exc.filename)
    frames = []
    tb = exc.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next
    for frame in reversed(frames):
        for value in frame.f_locals.values():
            path = _as_path(value)
            if path is not None:
                return path
    return None


def _as_path(value) -> str | None:
    try:
        candidates = (value, getattr(value, "name", None), getattr(value, "filename", None))
    except Exception:  # noqa: BLE001 - an object whose attributes fail names no file
        return None
    for v in candidates:
        if isinstance(v, (str, os.PathLike)) and not isinstance(v, bytes):
            try:
                p = os.path.abspath(os.fspath(v))
            except (TypeError, ValueError):
                continue
            if any(p.startswith(root + os.sep) for root in _ROOTS):
                return p
    return None


def write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 text atomically (a ``.part`` file renamed into place)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def write_json(data: dict, path: str | Path) -> None:
    """Write JSON atomically; NaN and inf are refused (give them as None)."""
    write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
