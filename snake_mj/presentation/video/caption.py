"""The video's captions, composited onto each rendered RGB frame with numpy and Pillow: a top
band (scenario, plant, friction and actuation, simulated time), a panel with one row per robot
(its colour, cross-track and synchronisation error, v_t against v_t,ref), for a run with
faults a line under the band listing the active ones, and, for a run that stopped, a red banner
saying where and why.

:class:`CaptionSpec` is what does not change during a video (texts, colours); its values per
frame are (R, 4) arrays of :data:`VALUES` (:func:`record_values`, :func:`sample_values`,
:func:`state_values`).
:class:`Captioner` draws them: static text is rasterised once into masks, only the numbers are
drawn per frame, into small greyscale images (docs/video.md, *Captions*, and
experiments/bench_video.py measure it against MuJoCo's own overlay text).
"""

from __future__ import annotations

import importlib.util
import math
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from snake_mj.core import palette

__all__ = ["CaptionSpec", "Captioner", "VALUES", "caption_spec", "record_values", "caption_font",
           "sample_values", "state_values", "plant_label", "BANNER_S"]

VALUES = ("cross_track", "sync_err", "vt", "vt_ref")
"""The per-robot values of a frame's panel, in this order (record signal names)."""
BANNER_S = 1.0
"""A stopped run's banner shows in its last frames, this long [s of simulated time]."""
MAX_ROWS = 8
"""At most this many robots get a panel row (the rest are counted)."""
_GLYPHS = " 0123456789+-./=ts"  # the characters drawn per frame (the atlas)
_FAIL_RGB = (190, 30, 30)


def plant_label(scenario, plant: str) -> str:
    """``"MuJoCo (viscous friction, computed_torque)"`` or ``"simplified"``."""
    if plant == "mujoco":
        m = scenario.mujoco
        return f"MuJoCo ({m.friction} friction, {m.actuation})"
    return str(plant)


@dataclass(frozen=True)
class CaptionSpec:
    """The caption's unchanging part.

    Attributes:
      title: the top line (scenario and plant(s)).
      labels: one per robot (``"robot 1"``).
      colours: (R,) robot colours, RGB 0-255.
      stop_t: the time [s] a run stopped at (None: it completed); stop_why: why.
      stop_plant: whose run stopped (``"MuJoCo"``), for the banner.
      banner_to_end: the banner shows from ``stop_t`` to the video's end (a transfer video,
        whose ghost goes on) rather than in the last :data:`BANNER_S`.
      faults: the run has faults: each frame gets a fault line (``draw(fault_line=)``).
    """

    title: str
    labels: tuple[str, ...]
    colours: tuple[tuple[int, int, int], ...]
    stop_t: float | None = None
    stop_why: str = ""
    stop_plant: str = "the"
    banner_to_end: bool = False
    faults: bool = False

    def banner(self, t: float, t_end: float) -> str | None:
        """The banner's text at frame time ``t`` [s] of a video ending at ``t_end``, or None."""
        if self.stop_t is None:
            return None
        shown = t >= self.stop_t - 1e-9 if self.banner_to_end else t >= t_end - BANNER_S - 1e-9
        if not shown:
            return None
        return f"{self.stop_plant} run stopped at t = {self.stop_t:.2f} s: {self.stop_why}"


def caption_spec(scenario, plant: str, *, meta: dict | None = None, t_last: float = math.nan,
                 title: str | None = None, banner_to_end: bool = False,
                 faults: bool = False) -> CaptionSpec:
    """The caption of a run of ``scenario`` on ``plant``; ``meta`` (the record's) gives a
    stopped run's banner (``failure``; ``failure_time_s``, else ``t_last``, its last sample's
    time [s])."""
    meta = meta or {}
    n = scenario.n_robots
    stop_t = None
    if not meta.get("completed", True):
        stop_t = float(meta.get("failure_time_s", t_last))
    label = "MuJoCo" if plant == "mujoco" else plant
    return CaptionSpec(
        title=title or f"{scenario.name} | {plant_label(scenario, plant)}",
        labels=tuple(f"robot {rb.id}" for rb in scenario.formation.robots),
        colours=tuple(tuple(int(round(255 * c)) for c in palette.robot_rgb01(j))
                      for j in range(n)),
        stop_t=stop_t, stop_why=str(meta.get("failure") or ""), stop_plant=label,
        banner_to_end=banner_to_end, faults=faults)


def record_values(record, idx: np.ndarray) -> np.ndarray:
    """(K, R, 4) :data:`VALUES` of a record at its rows ``idx`` (NaN where not recorded)."""
    return np.stack([np.asarray(record.get(name), float)[idx] for name in VALUES], -1)


def sample_values(scenario, sample) -> np.ndarray:
    """(R, 4) :data:`VALUES` of one :class:`~snake_mj.simulation.runner.Sample` (the record's
    derived signals, computed for that one sample)."""
    return state_values(scenario, sample.state, sample.output.signals.get("vt_ref"))


def state_values(scenario, state, vt_ref=None) -> np.ndarray:
    """(R, 4) :data:`VALUES` of one :class:`~snake_mj.core.interface.ReducedState` (the
    record's derived signals, computed for that state); ``vt_ref`` (R,) [m/s], None: not
    known (NaN, drawn as a dash)."""
    from snake_mj.simulation.derived import derive

    sig = {k: np.asarray(getattr(state, k), float)[None]
           for k in ("theta", "px", "py", "vn", "v_theta", "vt", "pt")}
    d = derive(scenario, sig)
    vt_ref = np.full(scenario.n_robots, np.nan) if vt_ref is None else np.asarray(vt_ref, float)
    return np.stack([d["cross_track"][0], d["sync_err"][0], sig["vt"][0], vt_ref], -1)


def caption_font(size: int) -> ImageFont.ImageFont:
    """DejaVu Sans Mono (matplotlib's copy) at ``size`` px, else Pillow's default font."""
    spec = importlib.util.find_spec("matplotlib")
    if spec is not None and spec.origin:
        path = Path(spec.origin).parent / "mpl-data" / "fonts" / "ttf" / "DejaVuSansMono.ttf"
        if path.is_file():
            return ImageFont.truetype(str(path), size)
    return ImageFont.load_default(size)


def _num(v: float, fmt: str) -> str:
    return format(v, fmt) if math.isfinite(v) else "  -  "


class Captioner:
    """Draws a :class:`CaptionSpec` and a frame's values onto (H, W, 3) uint8 frames, in place.

    Args:
      spec: the caption.
      width, height: the frame size [px]; the font is sized to the height.
      t_end: the video's last frame time [s] (when the banner starts).
      ghost: a note for the legend row (``"ghost: simplified"``), or None.
      pair: two plants' short names (``("mj", "sim")``): each row shows both plants' values,
        ``values`` (R, 8) = the first plant's :data:`VALUES` then the second's.
    """

    def __init__(self, spec: CaptionSpec, width: int, height: int, *, t_end: float,
                 ghost: str | None = None, pair: tuple[str, str] | None = None):
        self.spec, self.width, self.height, self.t_end = spec, int(width), int(height), t_end
        self.size = max(8, int(round(self.height / 40)))
        self.font = caption_font(self.size)
        self.line = self.size + max(2, self.size // 4)
        self.pad = max(2, self.size // 3)
        self.char = max(1, int(round(self.font.getlength("0"))))
        # the glyph atlas (cell = the font's advance, rounded) for the per-frame text
        self.cell = self.char
        self._code = np.zeros(256, np.intp)  # byte -> atlas row (unknown: the blank)
        atlas = np.zeros((len(_GLYPHS), self.line, self.cell), np.uint8)
        for i, ch in enumerate(_GLYPHS):
            self._code[ord(ch)] = i
            self._text_into(atlas[i], 0, 0, ch)
        self._atlas = np.repeat(atlas[..., None], 3, -1)
        # top band: title (static), time (per frame)
        self.top_h = 2 * self.line + self.pad
        self.top_w = min(self.width, int(self.font.getlength(spec.title)) + 2 * self.pad)
        self.title_mask = np.repeat(self._mask(self.top_w, self.line, spec.title)[..., None], 3, -1)
        # panel: header (static), one row per robot (swatch, label static; numbers per frame)
        self.rows = min(len(spec.labels), MAX_ROWS)
        more = len(spec.labels) - self.rows
        self.pair = pair
        if pair:
            a, b = pair
            head = (f"{'':8s} {'e_ct ' + a + '/' + b:>13s} {'e_sync ' + a + '/' + b:>13s} "
                    f"{'v_t ' + a + '/' + b:>11s} [m, m/s]")
        else:
            head = f"{'':8s} {'e_ct':>6s} {'e_sync':>6s} {'v_t/v_t,ref':>11s} [m, m/s]"
        if ghost:
            head = f"{head}  {ghost}"
        lines = [head] + [f"{lb[:8]:8s}" for lb in spec.labels[:self.rows]]
        if more:
            lines.append(f"+{more} more")
        self.num_x = self.pad + self.line + 9 * self.char  # where the numbers start
        self.panel_w = min(self.width, self.num_x + self.pad
                           + max((39 if pair else 27) * self.char, int(self.font.getlength(head)) - 8 * self.char))
        self.panel_h = len(lines) * self.line + self.pad
        self.panel_y = self.height - self.panel_h
        self.panel_mask = np.zeros((self.panel_h, self.panel_w), np.uint8)
        for i, text in enumerate(lines):
            x = self.pad if i > self.rows else self.pad + self.line
            self._text_into(self.panel_mask, x, self.pad // 2 + i * self.line, text)
        self.panel_mask = np.repeat(self.panel_mask[..., None], 3, -1)
        self._fault_masks: dict[str, np.ndarray] = {}  # a fault line's mask, once per text

    # -- masks ---------------------------------------------------------------------------------

    def _mask(self, w: int, h: int, text: str) -> np.ndarray:
        m = np.zeros((max(h, 1), max(w, 1)), np.uint8)
        self._text_into(m, self.pad, 0, text)
        return m

    def _text_into(self, mask: np.ndarray, x: int, y: int, text: str) -> None:
        img = Image.fromarray(mask)
        ImageDraw.Draw(img).text((x, y), text, fill=255, font=self.font)
        mask[:] = np.asarray(img)

    @staticmethod
    def _shade(region: np.ndarray) -> None:
        """Darken to a quarter (a shift: cheaper than a division)."""
        np.right_shift(region, 2, out=region)

    @staticmethod
    def _ink(region: np.ndarray, mask: np.ndarray) -> None:
        """Lighten ``region`` (h, w, 3) to white where ``mask`` (h, w[, 3]) is: the masks drawn
        per frame are 3-channel already (a broadcast channel axis is several times slower)."""
        if mask.ndim == 2:
            mask = mask[..., None]
        h, w = min(region.shape[0], mask.shape[0]), min(region.shape[1], mask.shape[1])
        part = region[:h, :w]
        np.maximum(part, mask[:h, :w], out=part)

    # -- per frame -----------------------------------------------------------------------------

    def _live(self, region: np.ndarray, x: int, y: int, text: str) -> None:
        """Ink ``text`` (characters of the glyph atlas) at (x, y) of ``region``: the glyphs'
        masks side by side, one numpy gather (no font rendering per frame)."""
        idx = np.frombuffer(text.encode("ascii", "replace"), np.uint8)
        strip = self._atlas[self._code[idx]]                  # (L, line, cell, 3)
        strip = strip.transpose(1, 0, 2, 3).reshape(self.line, -1, 3)
        self._ink(region[y:y + self.line, x:], strip)

    def draw(self, frame: np.ndarray, t: float, values: np.ndarray | None,
             fault_line: str | None = None) -> np.ndarray:
        """Caption ``frame`` (H, W, 3) uint8, in place, for time ``t`` [s] and the robots'
        :data:`VALUES` ``values`` (R, 4) (None: no numbers) and, when the spec has faults,
        the frame's ``fault_line`` (under the top band); return it."""
        top = frame[:self.top_h, :self.top_w]
        self._shade(top)
        self._ink(top, self.title_mask)
        self._live(top, self.pad, self.line, f"t = {t:.2f} s")

        panel = frame[self.panel_y:, :self.panel_w]
        self._shade(panel)
        self._ink(panel, self.panel_mask)
        y0 = self.pad // 2 + self.line
        if values is not None:
            for i, v in enumerate(values[:self.rows]):
                if self.pair:  # both plants: e_ct a/b, e_sync a/b, v_t a/b
                    text = (f"{_num(v[0], '+6.3f')}/{_num(v[4], '+6.3f')} "
                            f"{_num(v[1], '+6.3f')}/{_num(v[5], '+6.3f')} "
                            f"{_num(v[2], '5.3f')}/{_num(v[6], '5.3f')}")
                else:
                    text = (f"{_num(v[0], '+6.3f')} {_num(v[1], '+6.3f')} "
                            f"{_num(v[2], '5.3f')}/{_num(v[3], '5.3f')}")
                self._live(panel, self.num_x, y0 + i * self.line, text)
        s = max(2, self.size - 2)
        for i in range(self.rows):  # colour swatches
            y = y0 + i * self.line + (self.line - s) // 2
            panel[y:y + s, self.pad:self.pad + s] = self.spec.colours[i]

        if self.spec.faults and fault_line:
            self._fault_line(frame, fault_line)
        banner = self.spec.banner(t, self.t_end)
        if banner:
            self._banner(frame, banner)
        return frame

    def _fault_line(self, frame: np.ndarray, text: str) -> None:
        """The fault line on a shaded band under the top band, its mask rasterised once per
        distinct text (the active faults change only at window edges)."""
        mask = self._fault_masks.get(text)
        if mask is None:
            w = min(self.width, int(self.font.getlength(text)) + 2 * self.pad)
            mask = np.repeat(self._mask(w, self.line, text)[..., None], 3, -1)
            self._fault_masks[text] = mask
        band = frame[self.top_h:self.top_h + self.line, :mask.shape[1]]
        self._shade(band)
        self._ink(band, mask)

    def banner_lines(self, text: str, max_lines: int = 2) -> list[str]:
        """``text`` wrapped into at most ``max_lines`` lines that each fit the frame's width
        between the margins, as the font draws them (measured, not counted in rounded
        character cells: a rounded-down advance once let a banner run off the right edge)."""
        room = self.width - 2 * self.pad
        per_line = max(8, int(room // self.font.getlength("0")))
        while True:
            lines = textwrap.wrap(text, per_line, max_lines=max_lines, placeholder=" ...") or [""]
            if per_line <= 8 or all(self.font.getlength(line) <= room for line in lines):
                return lines
            per_line -= 1

    def _banner(self, frame: np.ndarray, text: str) -> None:
        """A red band across the frame above the panel, the text wrapped on 2 lines."""
        lines = self.banner_lines(text)
        h = len(lines) * self.line + self.pad
        y0 = max(self.top_h + (self.line if self.spec.faults else 0), self.panel_y - h - self.pad)
        band = frame[y0:y0 + h]
        band[:] = band // 4 + (np.array(_FAIL_RGB) * 3 // 4).astype(np.uint8)
        mask = np.zeros(band.shape[:2], np.uint8)
        self._text_into(mask, self.pad, self.pad // 2, "\n".join(lines))
        self._ink(band, mask)
