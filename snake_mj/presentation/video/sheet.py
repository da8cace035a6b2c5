"""Stills and contact sheets: rendered frames of a record (:func:`still`, :func:`stills`), and a grid of
such frames, each with a few lines of text under it (:func:`contact_sheet`, :func:`write_png`):
what ``snake-mj sweep --contact-sheet`` draws for chosen points of a sweep.

A still is the video's frame (:class:`~snake_mj.presentation.video.VideoScene`) at a time of
the record, by default its last sample, with the ``"top"`` camera (the whole run in view,
the trails showing the paths taken).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from snake_mj.presentation.video import cameras
from snake_mj.presentation.video.caption import caption_font
from snake_mj.presentation.video.render import FrameRenderer
from snake_mj.presentation.video.write import VideoScene, record_captioner
from snake_mj.simulation.record import RunRecord

__all__ = ["still", "stills", "contact_sheet", "write_png", "TEXT_LINES"]

TEXT_LINES = 3
"""Lines of text under each cell of a contact sheet."""
_OK_RGB, _FAIL_RGB, _INK = (40, 140, 60), (190, 30, 30), (20, 20, 20)


def still(record: RunRecord, *, width: int = 320, height: int = 240, camera: str = "top",
          t: float | None = None, caption: bool = False, fps: float = 10) -> np.ndarray:
    """The frame of ``record``'s video at ``fps`` nearest time ``t`` [s] (default: the last),
    (height, width, 3) uint8 RGB (the camera planned over all the video's frames, only this
    one drawn); ``caption``: with the video's captions."""
    return stills(record, times=None if t is None else [t], width=width, height=height,
                  camera=camera, caption=caption, fps=fps)[0]


def stills(record: RunRecord, *, times=None, width: int = 320, height: int = 240,
           camera: str = "top", caption: bool = False, fps: float = 10) -> list[np.ndarray]:
    """The frames of ``record``'s video at ``fps`` nearest each of ``times`` [s] (default: the
    last sample's), each (height, width, 3) uint8 RGB: one scene and one OpenGL context for
    all of them, the camera planned over all the video's frames (as :func:`still`)."""
    if len(record.t) == 0:
        raise ValueError("the record has no samples")
    scene = VideoScene(record, fps=fps, width=width, height=height, camera=camera)
    ks = ([scene.n_frames - 1] if times is None else
          [int(k) for k in cameras.nearest(scene.times, np.asarray(times, float).reshape(-1))])
    cap = record_captioner(record, width, height, float(scene.times[-1]),
                           faults=scene.faults is not None) if caption else None
    frames = []
    with FrameRenderer(scene.model, width, height) as renderer:
        for k in ks:
            frame = renderer.draw(scene.scene, scene.pose(k))
            if cap is not None:
                cap.draw(frame, float(scene.times[k]), scene.values[k], scene.fault_line(k))
            frames.append(frame)
    return frames


def contact_sheet(cells: list[tuple[np.ndarray, list[str], bool]], *, columns: int | None = None,
                  title: str = "") -> np.ndarray:
    """A grid of frames (all one size), each with :data:`TEXT_LINES` lines of text under it
    (a green or red bar beside: ``ok``), row by row, ``columns`` wide (default about
    square), a ``title`` line on top; (H, W, 3) uint8 RGB.

    ``cells``: (frame (h, w, 3) uint8, text lines, ok) per cell."""
    if not cells:
        raise ValueError("a contact sheet needs at least one cell")
    h, w = cells[0][0].shape[:2]
    if any(c[0].shape[:2] != (h, w) for c in cells):
        raise ValueError("the cells' frames differ in size")
    n = len(cells)
    cols = columns or int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    size = max(9, h // 20)
    font = caption_font(size)
    line = size + 3
    text_h = TEXT_LINES * line + 4
    gap = 4
    top = line + 2 * gap if title else gap
    sheet_w, sheet_h = cols * (w + gap) + gap, top + rows * (h + text_h + gap)
    img = Image.new("RGB", (sheet_w, sheet_h), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    if title:
        draw.text((gap, gap), title, fill=_INK, font=font)
    per_line = max(8, int((w - 8) / max(font.getlength("0"), 1)))
    for i, (frame, lines, ok) in enumerate(cells):
        x, y = gap + (i % cols) * (w + gap), top + (i // cols) * (h + text_h + gap)
        img.paste(Image.fromarray(np.ascontiguousarray(frame)), (x, y))
        draw.rectangle([x, y + h, x + 3, y + h + text_h - 1], fill=_OK_RGB if ok else _FAIL_RGB)
        for j, text in enumerate(lines[:TEXT_LINES]):
            if len(text) > per_line:
                text = text[:per_line - 3] + "..."
            draw.text((x + 6, y + h + 2 + j * line), text, fill=_INK, font=font)
    return np.asarray(img)


def write_png(image: np.ndarray, path: str | Path) -> Path:
    """Write (H, W, 3) uint8 RGB ``image`` as a PNG at ``path``; return the path."""
    path = Path(path)
    Image.fromarray(np.ascontiguousarray(image)).save(path, format="PNG")
    return path
