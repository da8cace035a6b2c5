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
  any other, its metrics saying ``completed: false`` and why, and the traceback of an
  exception goes to ``error.log``.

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
from dataclasses import dataclass
from pathlib import Path

from snake_mj.core import config as cfg
from snake_mj.analysis.metrics import compute_metrics, write_json
from snake_mj.simulation.record import RunRecord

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


def write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


@dataclass(frozen=True)
class OutputOptions:
    """Which sinks a run feeds besides metrics, arrays and the resolved config."""

    rrd: bool = True
    video: bool = True
    figures: bool = True
    camera: str = "track"
    fps: float = 30.0
    size: tuple[int, int] = (640, 480)


def planned_files(opts: "OutputOptions") -> list[str]:
    """What :func:`write_outputs` writes with ``opts`` (relative paths), for the clash check."""
    names = ["scenario.toml", "timeseries.npz", "metrics.json"]
    if opts.rrd:
        names.append("run.rrd")
    if opts.figures:
        from snake_mj.presentation.figures import RUN_FIGURES
        names += [f"figures/{stem}.png" for stem, _ in RUN_FIGURES]
    if opts.video:
        names.append("video.mp4")
    return names


def write_error_log(record: RunRecord, stage: Path) -> list[str]:
    """``error.log`` with the failure and the traceback of an exception, when there is one."""
    trace = record.meta.get("traceback")
    if not trace:
        return []
    write_text(stage / ERROR_LOG, f"{record.meta.get('failure')}\n\n{trace}")
    return [ERROR_LOG]


def write_outputs(record: RunRecord, stage: Path, opts: OutputOptions, *,
                  video=None) -> tuple[dict, list[str], list[str]]:
    """Feed every requested sink from the one record, in ``stage``; return (metrics, the
    files written relative to ``stage``, errors of sinks that failed).

    A run that did not complete (divergence, exception, Ctrl-C) still gets its metrics,
    arrays, recording and figures; its video is skipped (no half-run video under the final
    name). A sink that fails, or is interrupted, does not stop the others: its error is
    returned, and recorded in metrics.json (``output_errors``), which is written last.

    ``video``: a :class:`~snake_mj.presentation.video.VideoStream` that watched the run (rendering
    during it); it is closed after the other sinks, so that its last frames are drawn while
    they write (aborted for a run that did not complete). Without one the video is rendered
    from the record.
    """
    complete = record.meta.get("completed", True)
    if video is not None and not (opts.video and complete):
        video.abort()  # no video for this run: stop the worker before writing the rest
    write_text(stage / "scenario.toml", cfg.dumps_toml(record.scenario))
    record.save(stage / "timeseries.npz")
    written = ["scenario.toml", "timeseries.npz", *write_error_log(record, stage)]
    errors: list[str] = []
    stopped = []

    def sink(name, fn):
        if stopped:  # asked to stop: no more slow sinks (the cheap files are already there)
            errors.append(f"{name}: skipped after the interruption")
            if video is not None:
                video.abort()
            return
        try:
            for p in fn():
                written.append(Path(p).relative_to(stage).as_posix())
        except Exception as exc:  # noqa: BLE001 - one failed sink does not cost the others
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
        except KeyboardInterrupt as exc:  # Ctrl-C or a signal while it wrote: the rest is kept
            errors.append(f"{name}: interrupted ({str(exc) or 'SIGINT'})")
            stopped.append(name)

    if opts.rrd:
        from snake_mj.presentation.rrd import write_rrd
        sink("run.rrd", lambda: [write_rrd(record, stage / "run.rrd")])
    if opts.figures:
        from snake_mj.presentation.figures import plot_run
        sink("figures", lambda: plot_run(record, stage / "figures"))
    if opts.video:
        if not complete:
            print("snake-mj: video skipped: the run did not complete", file=sys.stderr)
        elif video is not None:
            sink("video.mp4", lambda: [video.close()])
        else:
            from snake_mj.presentation.video import write_video
            sink("video.mp4", lambda: [write_video(record, stage / "video.mp4", fps=opts.fps,
                                                   width=opts.size[0], height=opts.size[1],
                                                   camera=opts.camera)])
    metrics = compute_metrics(record)
    if errors:
        metrics["output_errors"] = errors
    write_json(metrics, stage / "metrics.json")
    written.append("metrics.json")
    return metrics, written, errors
