"""A run's video and stills shown inline in a notebook (Jupyter, Colab, VS Code), through
mediapy (``mediapy.show_video``, ``mediapy.show_images``).

    from snake_mj.presentation import notebook
    notebook.show_video(record)                       # rendered from the record, H.264 inline
    notebook.show_video_file("out/demo/video.mp4")    # an MP4 already written, embedded as is
    notebook.show_stills(record, times=[0, 10, 20])   # frames at these times [s], in a row

``record`` is a :class:`~snake_mj.simulation.record.RunRecord` (``RunRecord.load`` of a run's
``timeseries.npz`` works); :class:`snake_mj.studies.run.RunResult` has ``show_video`` and
``show_stills`` methods that call these. The frames are the video pipeline's
(:func:`~snake_mj.presentation.video.render_frames`, :func:`~snake_mj.presentation.video.stills`),
so a notebook shows what ``snake-mj run`` writes. mediapy drives the same ffmpeg as the
encoder (:func:`~snake_mj.presentation.video.ffmpeg_exe`). Each function displays its HTML
(IPython's ``display``) and returns None, or with ``return_html=True`` returns the HTML and
displays nothing (outside a notebook, for tests or a page of one's own).
"""

from __future__ import annotations

from pathlib import Path

import mediapy
import numpy as np

from snake_mj.presentation.video import cameras, ffmpeg_exe, render_frames, stills
from snake_mj.simulation.record import RunRecord

__all__ = ["show_video", "show_video_file", "show_stills", "use_project_ffmpeg"]

DEFAULT_STILLS = 4
"""Stills :func:`show_stills` shows when no times are given: evenly spaced, first to last."""
STILLS_FPS = 10
"""Frame rate [1/s] of the video the stills are taken from: each shows the frame nearest its
time, on a 0.1 s grid (its title says which)."""


def use_project_ffmpeg() -> str:
    """Point mediapy at the encoder's ffmpeg (``$SNAKE_MJ_FFMPEG`` or imageio-ffmpeg's
    bundled binary; no system ffmpeg needed); return its path."""
    exe = ffmpeg_exe()
    mediapy.set_ffmpeg(exe)
    return exe


def show_video(record: RunRecord, *, fps: float = 30, width: int = 480, height: int = 360,
               camera: str = "track", caption: bool = True, title: str | None = None,
               return_html: bool = False) -> str | None:
    """Render ``record``'s video (``fps`` [1/s], ``width`` x ``height`` [px], ``camera``,
    ``caption``: as :func:`~snake_mj.presentation.video.write_video`) and show it inline
    (``mediapy.show_video``; frames are encoded as they are drawn, none kept in memory)."""
    cameras.check_camera(camera)
    use_project_ffmpeg()
    frames = render_frames(record, fps=fps, width=width, height=height, camera=camera,
                           caption=caption)
    return mediapy.show_video(frames, fps=fps, title=title, return_html=return_html)


def show_video_file(path: str | Path, *, width: int | None = None, title: str | None = None,
                    return_html: bool = False) -> str | None:
    """Show the MP4 at ``path`` inline as it is encoded (no re-encoding), ``width`` [px]
    wide (default: its own width; the height keeps its aspect)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such video file")
    use_project_ffmpeg()
    with mediapy.VideoReader(path) as reader:
        h, w = reader.shape
    if width is not None and not (isinstance(width, int) and width > 0):
        raise ValueError(f"width = {width!r}: must be a positive integer [px]")
    shown_w = int(width or w)
    html = mediapy.html_from_compressed_video(path.read_bytes(), shown_w,
                                              int(round(shown_w * h / w)), title=title)
    if return_html:
        return html
    from IPython.display import HTML, display
    display(HTML(html))
    return None


def show_stills(record: RunRecord, *, times=None, width: int = 320, height: int = 240,
                camera: str = "top", caption: bool = False, columns: int | None = None,
                return_html: bool = False) -> str | None:
    """Show the frames of ``record``'s video nearest ``times`` [s] in a row (``columns`` per
    row), each titled with its time; default :data:`DEFAULT_STILLS` times evenly spaced
    from the first sample to the last. ``camera`` ``"top"`` (default) shows the whole run
    with its trails; the frame size and ``caption`` as in :func:`show_video`."""
    cameras.check_camera(camera)
    t = np.asarray(record.t, float)
    if len(t) == 0:
        raise ValueError("the record has no samples")
    ts = (np.linspace(t[0], t[-1], DEFAULT_STILLS) if times is None
          else np.asarray(times, float).reshape(-1))
    if len(ts) == 0:
        raise ValueError("times: give at least one time [s]")
    bad = ts[~np.isfinite(ts) | (ts < t[0]) | (ts > t[-1])]
    if len(bad):
        raise ValueError(f"times: {bad[0]:g} s is outside the record's "
                         f"[{t[0]:g}, {t[-1]:g}] s")
    frames = stills(record, times=ts, width=width, height=height, camera=camera,
                    caption=caption, fps=STILLS_FPS)
    grid = cameras.frame_times(float(t[-1]), STILLS_FPS)
    shown = grid[cameras.nearest(grid, ts)]            # the times the frames show
    return mediapy.show_images(frames, [f"t = {v:.1f} s" for v in shown], columns=columns,
                               return_html=return_html)
