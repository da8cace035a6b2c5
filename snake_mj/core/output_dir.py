"""Writing a run's files without losing anyone's data: the output directory policy.

A command writes its files into a staging directory beside ``--out`` and moves them into place
only at the end (:class:`OutputDir`), with a manifest (``manifest.json``) that names every file
it wrote. So:

- a user's files are never removed or overwritten: a file the new run would write that the
  directory's manifest does not name is refused before anything runs (exit 2 naming the file;
  ``force=True``, the CLI's ``--force``, replaces it);
- a later run into the same directory replaces the earlier run's files (those its manifest
  names) and nothing else; the other files of the directory are left as they are;
- until the new run's files are moved into place (with termination signals held off for
  those few renames), the earlier run is intact: a run that dies before that, or fails before
  it has recorded anything, leaves it as it was;
- a run that failed with a record (divergence, an exception, an interrupt) is written like
  any other (snake_mj.studies.run), its metrics saying ``completed: false`` and why, and the
  traceback of an exception goes to ``error.log``.

Every file is also written under a temporary name and renamed, so a reader never sees half a
file.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path

from snake_mj.core import config as cfg

MANIFEST = "manifest.json"
ERROR_LOG = "error.log"
_STAGING = ".snake_mj-staging-"
_HELD = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _read_manifest(path: Path) -> list[str] | None:
    """The files the manifest at ``path`` names; None when there is none; raises ConfigError
    for a manifest.json that snake_mj did not write (a user's file)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, UnicodeDecodeError):
        data = None
    if not (isinstance(data, dict) and data.get("snake_mj_manifest") == 1
            and isinstance(data.get("files"), list)):
        raise cfg.ConfigError(f"--out {path.parent}: {MANIFEST} exists and was not written by "
                              "snake_mj; choose another --out")
    return [str(f) for f in data["files"]]


class OutputDir:
    """One run's output directory, written through a staging directory (module docstring).

    Usage::

        out = OutputDir(path, planned=["metrics.json", "figures/heading.png"])   # checks only
        with out as stage:                # a fresh directory beside ``path``
            ...write files under stage...
            out.commit(["metrics.json", ...], completed=True)   # paths relative to stage

    Leaving the block without :meth:`commit` (an exception, an interrupt) removes the staging
    directory and leaves ``path`` as it was.
    """

    def __init__(self, path: str | Path, *, planned: Iterable[str] = (), force: bool = False):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise cfg.ConfigError(f"--out {self.path}: exists and is not a directory")
        for part in self.path.parents:
            if part.exists():
                if not part.is_dir():
                    raise cfg.ConfigError(f"--out {self.path}: {part} is not a directory")
                if not os.access(part, os.W_OK | os.X_OK):
                    raise cfg.ConfigError(f"--out {self.path}: {part} is not writable")
                break
        self.previous = _read_manifest(self.path / MANIFEST) if self.path.is_dir() else None
        self.force = force
        self._stage: Path | None = None
        self.check(planned)

    def check(self, names: Iterable[str]) -> None:
        """Refuse (ConfigError) to write over a file that is not the earlier run's."""
        ours = set(self.previous or ())
        for name in [*names, ERROR_LOG]:
            target = self.path / name
            for parent in Path(name).parents:   # no --force for these: a rename cannot fix them
                if str(parent) != "." and (self.path / parent).exists() and \
                        not (self.path / parent).is_dir():
                    raise cfg.ConfigError(f"--out {self.path}: {parent} is a file, where this run "
                                          "writes a directory; move it or choose another --out")
            if target.is_dir():
                raise cfg.ConfigError(f"--out {self.path}: {name} is a directory, where this run "
                                      "writes a file; move it or choose another --out")
            if target.exists() and name not in ours and not self.force:
                raise cfg.ConfigError(f"--out {self.path}: {name} exists and is not a file of an "
                                      "earlier snake_mj run (not in its manifest); move it, choose "
                                      "another --out, or pass --force to replace it")

    # -- staging ----------------------------------------------------------------------------

    def __enter__(self) -> Path:
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            _remove_stale_staging(parent)
            self._stage = parent / f"{_STAGING}{self.path.name}-{os.getpid()}"
            if self._stage.exists():
                shutil.rmtree(self._stage)
            self._stage.mkdir()
        except OSError as exc:
            raise cfg.ConfigError(f"--out {self.path}: cannot write there ({exc.strerror or exc})") from None
        return self._stage

    def __exit__(self, *exc) -> None:
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None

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
            for name in self.previous or ():
                if name not in files and name not in keep and name != MANIFEST:
                    (self.path / name).unlink(missing_ok=True)
                    _remove_empty_parents(self.path / name, self.path)
            for name in files:
                (self.path / name).parent.mkdir(parents=True, exist_ok=True)
                os.replace(stage / name, self.path / name)
            manifest = {"snake_mj_manifest": 1, "files": files + keep, "written": time.strftime(
                "%Y-%m-%dT%H:%M:%S%z"), "command": sys.argv[1:], **info}
            write_json(manifest, stage / MANIFEST)
            os.replace(stage / MANIFEST, self.path / MANIFEST)
        finally:
            for sig, handler in held.items():
                signal.signal(sig, handler)
        return [self.path / f for f in files + keep]


def _hold_signals() -> dict:
    """Replace the handlers of SIGINT, SIGTERM and SIGHUP by ones that do nothing; return the
    old ones. Python runs a handler between bytecodes, looking it up then, so this also
    absorbs a signal that came in just before (blocking it at the OS level would not)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, lambda signum, frame: None) for sig in _HELD}


def _remove_empty_parents(path: Path, top: Path) -> None:
    for parent in path.parents:
        if parent == top or top not in parent.parents:
            return
        try:
            parent.rmdir()
        except OSError:
            return


def _remove_stale_staging(parent: Path) -> None:
    """Staging directories left by a snake_mj process that no longer exists (killed hard)."""
    for d in parent.glob(f"{_STAGING}*"):
        pid = d.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid():
            try:
                os.kill(int(pid), 0)
            except ProcessLookupError:
                shutil.rmtree(d, ignore_errors=True)
            except PermissionError:
                pass


def write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 text atomically (a ``.part`` file renamed into place)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def write_json(data: dict, path: str | Path) -> None:
    """Write JSON atomically; NaN and inf are refused (give them as None)."""
    write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
