"""Notebook display (snake_mj.presentation.notebook, RunResult.show_video / show_stills) and
experiments/notebook.ipynb executed headless (nbclient).

The HTML that mediapy makes is read back: the embedded H.264 decoded (mediapy), the PNG stills
decoded (Pillow) and compared with the frames the video pipeline draws.
"""

from __future__ import annotations

import base64
import io
import re
from pathlib import Path

import numpy as np
import pytest

from snake_mj.presentation import video

video.select_gl_backend()  # before mujoco is first imported (when this module is the first)

from snake_mj.core import config as cfg  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

mediapy = pytest.importorskip("mediapy")
from snake_mj.presentation import notebook  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
W, H, FPS = 160, 120, 10
_VIDEO_SRC = re.compile(r'src="data:video/mp4;base64,([^"]+)"')
_IMG_SRC = re.compile(r'src="data:image/png;base64,([^"]+)"')


@pytest.fixture(scope="module")
def short_run(paper_formation, gl_ready):
    """2 s of the triangle on the simplified plant."""
    return simulate(paper_formation, plant="simplified", duration=2.0)


def _videos(html: str) -> list[bytes]:
    return [base64.b64decode(b) for b in _VIDEO_SRC.findall(html)]


def _images(html: str) -> list[np.ndarray]:
    from PIL import Image
    return [np.asarray(Image.open(io.BytesIO(base64.b64decode(b))).convert("RGB"))
            for b in _IMG_SRC.findall(html)]


def test_show_video_embeds_the_records_frames(short_run):
    html = notebook.show_video(short_run, fps=FPS, width=W, height=H, title="a title",
                               return_html=True)
    (data,) = _videos(html)
    assert "a title" in html
    frames = mediapy.decompress_video(data)
    assert frames.shape == (len(video.frame_times(2.0, FPS)), H, W, 3)
    drawn = np.stack(list(video.render_frames(short_run, fps=FPS, width=W, height=H)))
    # H.264 is lossy: the decoded frames are near the drawn ones, far from other frames
    err = np.abs(frames.astype(int) - drawn.astype(int)).mean(axis=(1, 2, 3))
    assert err.max() < 6.0
    assert np.abs(frames[0].astype(int) - drawn[-1].astype(int)).mean() > err.max()


def test_show_stills_are_the_pipelines_frames_at_the_times_given(short_run):
    html = notebook.show_stills(short_run, times=[0.0, 1.04, 2.0], width=W, height=H,
                                return_html=True)
    got = _images(html)
    assert [f"t = {v} s" in html for v in ("0.0", "1.0", "2.0")] == [True] * 3
    want = video.stills(short_run, times=[0.0, 1.04, 2.0], width=W, height=H)
    assert len(got) == 3 and all(np.array_equal(a, b) for a, b in zip(got, want))  # PNG: exact
    assert not np.array_equal(got[0], got[2])
    assert np.array_equal(want[1], video.still(short_run, t=1.0, width=W, height=H))
    assert len(_images(notebook.show_stills(short_run, width=W, height=H, return_html=True))) \
        == notebook.DEFAULT_STILLS


@pytest.mark.parametrize("times, match", [([2.5], "2.5 s is outside the record's"),
                                          ([], "at least one"),
                                          ([float("nan")], "nan s is outside")])
def test_show_stills_refuses_times_outside_the_record(short_run, times, match):
    with pytest.raises(ValueError, match=match):
        notebook.show_stills(short_run, times=times, return_html=True)


def test_show_video_file_embeds_the_file_as_written(short_run, tmp_path):
    path = video.write_video(short_run, tmp_path / "v.mp4", fps=FPS, width=W, height=H)
    html = notebook.show_video_file(path, width=2 * W, return_html=True)
    assert _videos(html) == [path.read_bytes()]
    assert f'width="{2 * W}" height="{2 * H}"' in html
    with pytest.raises(FileNotFoundError, match="no such video file"):
        notebook.show_video_file(tmp_path / "none.mp4")
    with pytest.raises(ValueError, match="width = 0"):
        notebook.show_video_file(path, width=0)


def test_run_result_shows_the_video_it_wrote_else_renders_one(paper_formation, gl_ready,
                                                              tmp_path):
    from snake_mj.studies.run import OutputOptions, RunResult, run

    data = cfg.to_dict(paper_formation)
    data["simulation"]["duration"] = 1.0
    sc = cfg.from_dict(data)
    res = run(sc, out=tmp_path / "a", outputs=OutputOptions(rrd=False, figures=False, fps=FPS,
                                                            size=(W, H)))
    assert res.ok and _videos(res.show_video(return_html=True)) == [
        (tmp_path / "a" / "video.mp4").read_bytes()]
    assert len(_images(res.show_stills(times=[0.5], width=W, height=H,
                                       return_html=True))) == 1
    no_video = RunResult(res.record, res.metrics, res.out, [p for p in res.files
                                                          if p.name != "video.mp4"])
    (data_b,) = _videos(no_video.show_video(width=W, return_html=True))
    assert mediapy.decompress_video(data_b).shape == (31, H, W, 3)   # 1 s at 30 fps, rendered


@pytest.mark.slow
def test_the_notebook_runs_headless_and_shows_video_and_stills(gl_ready):
    """experiments/notebook.ipynb executed by a fresh kernel: every cell runs; it shows two
    videos (rendered: 3 s at 15 fps; written by run()) and 4 + 2 stills (7 s on a quiet 2-core
    machine, 19 s at load 10)."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(ROOT / "experiments" / "notebook.ipynb", as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "commit the notebook without outputs"
    nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(ROOT / "experiments")}}).execute()
    html = "".join(o.get("data", {}).get("text/html", "") for c in nb.cells
                   if c.cell_type == "code" for o in c.outputs)
    videos = _videos(html)
    assert len(videos) == 2 and len(_images(html)) == 4 + 2
    assert mediapy.decompress_video(videos[0]).shape == (46, 240, 320, 3)
    assert mediapy.decompress_video(videos[1]).shape[0] == 46
