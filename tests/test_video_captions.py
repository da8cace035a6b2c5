"""Videos that explain themselves (issue 15): the captions (snake_mj.presentation.video.caption),
the transfer video's ghosts (video.transfer), stills and a sweep's contact sheet (video.sheet,
studies.sweep.sheet), the GPU device choice (video.gl) and the CLI flags.

Short runs of the paper's triangle, rendered small (160x120); the frames are taken before
encoding (render_frames / render_transfer_frames) or decoded back with mediapy.read_video.
"""

from __future__ import annotations

import json

from snake_mj.presentation import video

video.select_gl_backend()  # before mujoco is first imported (when this module is the first)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from helpers import decode_video  # noqa: E402

from snake_mj import cli  # noqa: E402
from snake_mj.core import palette  # noqa: E402
from snake_mj.presentation.video import caption, gl, sheet  # noqa: E402
from snake_mj.simulation.record import RunRecord  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402
from snake_mj.studies.sweep.sheet import boundary_points, parse_points  # noqa: E402

W, H, FPS = 160, 120, 5


def _differ(a, b) -> int:
    return int((np.abs(a.astype(int) - b.astype(int)).sum(-1) > 30).sum())


@pytest.fixture(scope="module")
def runs(paper_formation, gl_ready):
    """4 s of the triangle on both plants."""
    return (simulate(paper_formation, plant="mujoco", duration=4.0),
            simulate(paper_formation, plant="simplified", duration=4.0))


def _stopped(record: RunRecord, t_stop: float, why: str = "test stop") -> RunRecord:
    """``record`` cut at ``t_stop`` [s], its meta saying it failed there."""
    n = int(np.searchsorted(record.t, t_stop + 1e-9))
    return RunRecord(record.scenario, record.plant, record.t[:n],
                     {k: v[:n] for k, v in record.signals.items()},
                     dict(record.meta, completed=False, failure=why, failure_time_s=t_stop))


# -- the captioner alone (no OpenGL) ---------------------------------------------------------


def _captioner(paper_formation, **kw):
    spec = caption.caption_spec(paper_formation, "mujoco", **kw)
    return caption.Captioner(spec, 640, 480, t_end=10.0)


def test_caption_draws_only_its_areas_and_changes_with_time(paper_formation):
    cap = _captioner(paper_formation)
    base = np.full((480, 640, 3), 200, np.uint8)
    v = np.array([[0.1, -0.2, 0.19, 0.2]] * 3)
    a, b = cap.draw(base.copy(), 1.0, v), cap.draw(base.copy(), 2.0, v)
    top = (slice(0, cap.top_h), slice(0, cap.top_w))
    panel = (slice(cap.panel_y, 480), slice(0, cap.panel_w))
    assert _differ(a[top], b[top]) > 5                 # the time changed
    assert _differ(a[panel], b[panel]) == 0            # the values did not
    c = cap.draw(base.copy(), 1.0, v * 2)
    assert _differ(a[panel], c[panel]) > 5             # they change the panel
    outside = np.ones((480, 640), bool)
    outside[top] = outside[panel] = False
    assert (a[outside] == 200).all()                    # nothing else is touched
    for j in range(3):                                  # the colour legend: each robot's swatch
        want = np.array([round(255 * x) for x in palette.robot_rgb01(j)])
        assert (a[panel].reshape(-1, 3) == want).all(-1).sum() >= 16
    assert "MuJoCo (viscous friction, computed_torque)" in cap.spec.title
    assert cap.spec.title.startswith(paper_formation.name)


def test_stopped_run_banner_in_the_last_frames(paper_formation):
    meta = {"completed": False, "failure": "run diverged at t = 9.5 s: q", "failure_time_s": 9.5}
    cap = _captioner(paper_formation, meta=meta)
    red = caption._FAIL_RGB

    def reds(frame):
        return int(((frame[..., 0] > 120) & (frame[..., 1] < 110)).sum())

    base = np.full((480, 640, 3), 200, np.uint8)
    assert reds(cap.draw(base.copy(), 8.5, None)) == 0
    assert reds(cap.draw(base.copy(), 9.5, None)) > 1000
    assert cap.spec.banner(9.5, 10.0) == f"MuJoCo run stopped at t = 9.50 s: {meta['failure']}"
    assert red[0] > 150
    ok = _captioner(paper_formation)
    assert ok.spec.banner(10.0, 10.0) is None


# -- rendered videos -------------------------------------------------------------------------


@pytest.mark.slow
def test_captions_in_rendered_frames(runs):
    mj, _ = runs
    on = np.stack([f.copy() for f in video.render_frames(mj, fps=FPS, width=W, height=H)])
    off = np.stack([f.copy() for f in video.render_frames(mj, fps=FPS, width=W, height=H,
                                                          caption=False)])
    assert on.shape == off.shape == (len(video.frame_times(4.0, FPS)), H, W, 3)
    cap = video.Captioner(caption.caption_spec(mj.scenario, "mujoco"), W, H, t_end=4.0)
    band = (slice(0, cap.top_h), slice(0, cap.top_w))
    assert _differ(on[0][band], off[0][band]) > 20      # with vs without captions
    assert _differ(on[0][band], on[10][band]) > 3       # the time moved on
    panel = (slice(cap.panel_y, H), slice(0, cap.panel_w))
    assert _differ(on[5][panel], off[5][panel]) > 20


@pytest.mark.slow
def test_diverged_run_video_says_where(runs, tmp_path):
    mj, _ = runs
    stopped = _stopped(mj, 2.0)
    frames = np.stack([f.copy() for f in video.render_frames(stopped, fps=FPS, width=W,
                                                             height=H)])
    assert len(frames) == len(video.frame_times(2.0, FPS))

    def reds(frame):
        return int(((frame[..., 0] > 120) & (frame[..., 1] < 110) & (frame[..., 2] < 110)).sum())

    assert reds(frames[-1]) > 200 and reds(frames[0]) < 50


@pytest.mark.slow
def test_transfer_video_ghosts_frames_and_file(runs, tmp_path):
    mj, si = runs
    with_g = [f.copy() for f in video.render_transfer_frames(mj, si, fps=FPS, width=W,
                                                             height=H, caption=False)]
    without = [f.copy() for f in video.render_transfer_frames(mj, si, fps=FPS, width=W,
                                                              height=H, caption=False,
                                                              show_ghosts=False)]
    n = len(video.frame_times(4.0, FPS))
    assert len(with_g) == len(without) == n and with_g[0].shape == (H, W, 3)
    changed = (np.abs(with_g[-1].astype(int) - without[-1].astype(int)).sum(-1) > 30)
    assert changed.sum() > 40                           # the ghosts are there
    # ghost pixels are the robots' hues, pale: each robot's colour is found among them
    px = with_g[-1][changed].astype(float)
    for j in range(3):
        c = np.asarray(palette.robot_rgb01(j))
        cos = (px @ c) / np.linalg.norm(c) / np.maximum(np.linalg.norm(px, axis=-1), 1e-9)
        assert (cos > 0.9).sum() >= 3, f"robot {j + 1}'s ghost"
    out = video.write_transfer_video(mj, si, tmp_path / "t.mp4", fps=FPS, width=W, height=H)
    assert decode_video(out)[1].shape == (n, H, W, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.mp4"]


@pytest.mark.slow
def test_transfer_video_goes_on_after_mujoco_stops(runs):
    mj, si = runs
    stopped = _stopped(mj, 2.0, why="joint torque over the limit")
    scene = video.TransferScene(stopped, si, fps=FPS, width=W, height=H)
    assert scene.n_frames == len(video.frame_times(4.0, FPS))     # to the ghost's end
    k2 = int(2.0 * FPS)
    assert np.array_equal(scene.poses[-1], scene.poses[k2])       # MuJoCo's stay put
    assert not np.array_equal(scene.ghost_poses[-1], scene.ghost_poses[k2])  # the ghost moves
    cap = scene.captioner(W, H)
    assert "solid: MuJoCo" in cap.spec.title and "ghost: simplified" in cap.spec.title
    assert cap.spec.banner(1.0, 4.0) is None
    assert cap.spec.banner(3.0, 4.0).startswith("MuJoCo run stopped at t = 2.00 s: joint torque")


# -- stills and contact sheets -----------------------------------------------------------------


def test_contact_sheet_grid_one_cell_per_point():
    cells = [(np.full((24, 32, 3), 10 * (i + 1), np.uint8), [f"#{i}", "ok", ""], i % 2 == 0)
             for i in range(5)]
    img = sheet.contact_sheet(cells, title="t")
    cols, rows = 3, 2                                  # about square: ceil(sqrt(5)) columns
    size = max(9, 24 // 20)
    line = size + 3
    text_h, gap, top = sheet.TEXT_LINES * line + 4, 4, line + 8
    assert img.shape == (top + rows * (24 + text_h + gap), cols * (32 + gap) + gap, 3)
    for i, (frame, _, _) in enumerate(cells):           # each frame in its cell
        x, y = gap + (i % cols) * (32 + gap), top + (i // cols) * (24 + text_h + gap)
        assert np.array_equal(img[y:y + 24, x:x + 32], frame)
    with pytest.raises(ValueError):
        sheet.contact_sheet([])


def test_boundary_points_and_point_lists():
    rows = [{"point": i, "plant": "mujoco", "status": s, "axis.a": a, "axis.b": b}
            for i, (a, b, s) in enumerate([(1, 0, "completed"), (2, 0, "completed"),
                                           (3, 0, "failed"), (1, 1, "completed"),
                                           (2, 1, "failed"), (3, 1, "failed")])]
    assert boundary_points(rows, ["a", "b"], plant="mujoco") == [1, 2, 3, 4]
    assert boundary_points(rows, ["a", "b"], plant="simplified") == []
    none = [dict(r, status="completed") for r in rows]
    assert boundary_points(none, ["a", "b"], plant="mujoco") == [0]
    assert parse_points("boundary") is None and parse_points("3,4") == [3, 4]
    with pytest.raises(Exception, match="point indices"):
        parse_points("3;x")


@pytest.mark.slow
def test_sweep_contact_sheet_from_resimulation(tmp_path, gl_ready):
    from snake_mj.studies.sweep import spec as sweep_spec
    from snake_mj.studies.sweep.sheet import CELL, write_contact_sheet

    spec = sweep_spec.from_dict({
        "name": "tiny", "scenario": str(cli_root() / "experiments" / "paper_formation.toml"),
        "plants": ["mujoco"], "duration": 1.0,
        "axis": [{"key": "mujoco.timestep", "values": [0.001, 0.005]}]}, root=cli_root())
    rows = [{"point": 0, "plant": "mujoco", "status": "completed", "axis.mujoco.timestep": 0.001},
            {"point": 1, "plant": "mujoco", "status": "failed", "failure": "run diverged",
             "failure_time_s": 0.25, "axis.mujoco.timestep": 0.005}]
    path = write_contact_sheet(spec, rows, tmp_path / "sw")
    from PIL import Image

    img = np.asarray(Image.open(path))
    assert img.shape[1] == 2 * (CELL[0] + 4) + 4       # one cell per point, side by side
    assert img.shape[0] > CELL[1]
    manifest = json.loads((tmp_path / "sw" / "manifest.json").read_text())
    assert manifest["files"] == ["contact_sheet.png"]


def cli_root():
    from pathlib import Path
    return Path(__file__).resolve().parents[1]


def test_still_is_the_last_frame(runs):
    mj, _ = runs
    frames = [f.copy() for f in video.render_frames(mj, fps=10, width=W, height=H,
                                                    camera="top", caption=False)]
    assert np.array_equal(sheet.still(mj, width=W, height=H, camera="top"), frames[-1])
    assert np.array_equal(sheet.still(mj, width=W, height=H, camera="top", t=2.04), frames[20])


# -- GPU choice, CLI ---------------------------------------------------------------------------


@pytest.mark.parametrize("devices, want", [
    ((), None),
    (({"index": 0, "software": True, "cuda": None},), None),
    (({"index": 0, "software": True, "cuda": None}, {"index": 1, "software": False, "cuda": None}), 1),
    (({"index": 0, "software": False, "cuda": None}, {"index": 1, "software": True, "cuda": None}), None),
    (({"index": 0, "software": True, "cuda": None}, {"index": 1, "software": False, "cuda": 0}), None),
])
def test_hardware_egl_device(monkeypatch, devices, want):
    monkeypatch.setattr(gl, "egl_devices", lambda: devices)
    assert gl.hardware_egl_device() == want
    # set, then deleted: monkeypatch puts back the variable as it was before the test (a
    # device id left behind would break every later video of the session)
    monkeypatch.setenv("MUJOCO_EGL_DEVICE_ID", "0")
    monkeypatch.delenv("MUJOCO_EGL_DEVICE_ID")
    assert gl.prefer_hardware_egl() == want
    assert gl.os.environ.get("MUJOCO_EGL_DEVICE_ID") == (None if want is None else str(want))
    assert gl.prefer_hardware_egl() is None  # a value already set is kept


def test_cli_flags():
    p = cli.build_parser()
    assert p.parse_args(["run", "x.toml"]).caption is True
    assert p.parse_args(["run", "x.toml", "--no-caption"]).caption is False
    a = p.parse_args(["transfer", "x.toml", "--video", "--no-caption", "--size", "320x240"])
    assert a.video and a.caption is False
    assert p.parse_args(["sweep", "s.toml", "--contact-sheet"]).contact_sheet == "boundary"
    assert p.parse_args(["sweep", "s.toml", "--contact-sheet", "1,2"]).contact_sheet == "1,2"


def test_bad_contact_sheet_points_are_bad_input(tmp_path, capsys):
    code = cli.main(["sweep", str(tmp_path / "none.toml"), "--contact-sheet", "a,b"])
    assert code == 2 and "point indices" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_transfer_video(tmp_path, gl_ready):
    out = tmp_path / "tr"
    code = cli.main(["transfer", str(cli_root() / "experiments" / "paper_formation.toml"),
                     "--duration", "2", "--video", "--size", "160x120", "--fps", "5", "--out",
                     str(out), "--quiet"])
    assert code == 0
    assert "video.mp4" in json.loads((out / "manifest.json").read_text())["files"]
    assert decode_video(out / "video.mp4")[1].shape == (len(video.frame_times(2.0, 5)), 120, 160, 3)


@pytest.mark.slow
def test_cli_sweep_contact_sheet(tmp_path, gl_ready, capsys):
    toml = tmp_path / "tiny.toml"
    toml.write_text(f'name = "tiny"\nscenario = "{cli_root() / "experiments" / "paper_formation.toml"}"\n'
                    'plants = ["mujoco"]\nduration = 1.0\n\n[[axis]]\nkey = "mujoco.timestep"\n'
                    'values = [0.001, 0.005]\n')
    out = tmp_path / "out"
    assert cli.main(["sweep", str(toml), "--out", str(out), "--workers", "1", "--quiet",
                     "--contact-sheet", "0,1"]) == 0
    files = json.loads((out / "manifest.json").read_text())["files"]
    assert "contact_sheet.png" in files and "sweep.parquet" in files   # the table kept
    assert (out / "sweep.parquet").is_file()
    assert cli.main(["sweep", str(toml), "--out", str(out), "--replot", "--quiet",
                     "--contact-sheet", "7"]) == 2                     # no point 7
    assert "points are 0 .. 1" in capsys.readouterr().err


@pytest.mark.parametrize("width", [320, 480, 640, 1280])
def test_a_long_failure_banner_fits_the_frame(paper_formation, width):
    """Every line of a stopped run's banner, as the font draws it, fits between the frame's
    margins (a 640-px banner once ran off the right edge: "...(robot 3 joi"), and the text's
    start is kept."""
    why = ("joint torque: robot 3 joint 7: |tau| = 1.23e+04 N m > mujoco.max_torque = 1000 "
           "(robot 3 joint 7 limit reached while the gait frequency ran away at start-up)")
    cap = video.Captioner(caption.caption_spec(paper_formation, "mujoco", meta={
        "completed": False, "failure": why, "failure_time_s": 3.21}), width, width * 3 // 4,
        t_end=10.0)
    lines = cap.banner_lines(cap.spec.banner(10.0, 10.0))
    assert 1 <= len(lines) <= 2 and lines[0].startswith("MuJoCo run stopped at t = 3.21 s")
    assert all(cap.font.getlength(line) <= width - 2 * cap.pad for line in lines)
