"""Faults drawn in the video (issue 14, "recorded and visible"): ground patches, faulted joints,
push arrows and the caption's fault line (snake_mj.presentation.video.fault_overlay, scene, caption),
all from the record; a fault-free drawing unchanged.

A 4 s simplified run of the paper's triangle with a ground patch from 1 s, a locked joint
(robot 2, joint 5) from 2 s and a push on robot 1 over [3, 3.5) s, rendered at 320x240, 5 fps
(frames before encoding).
"""

from __future__ import annotations

from snake_mj.presentation import video

video.select_gl_backend()  # before mujoco is first imported (when this module is the first)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from snake_mj.core import config as cfg  # noqa: E402
from snake_mj.presentation.video import caption, fault_overlay  # noqa: E402
from snake_mj.presentation.video.write import VideoScene  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

W, H, FPS = 320, 240, 5
FAULTS = [{"kind": "ground", "x_min": -1.0, "x_max": 0.5, "y_min": -2.0, "y_max": 0.5,
           "c_t": 2.0, "c_n": 20.0, "start_s": 1.0},
          {"kind": "lock", "robot": 2, "joint": 5, "start_s": 2.0},
          {"kind": "push", "robot": 1, "force_y_n": 2.0, "start_s": 3.0, "end_s": 3.5}]


def _frame_of(t: float) -> int:
    return int(round(t * FPS))


def _patch_px(f: np.ndarray) -> np.ndarray:
    """Pixels of the amber patch over the grey floor (G close to R, B well below)."""
    r, g, b = (f[..., i].astype(int) for i in range(3))
    return (r > 120) & (g > 0.75 * r) & (b < 0.6 * r)


def _fault_px(f: np.ndarray) -> np.ndarray:
    """Magenta pixels (no robot colour of the triangle comes near)."""
    r, g, b = (f[..., i].astype(int) for i in range(3))
    return (r > 110) & (b > 110) & (g < 0.45 * np.minimum(r, b))


def _orange_px(f: np.ndarray) -> np.ndarray:
    """Robot 2's (tab10 orange) links."""
    r, g, b = (f[..., i].astype(int) for i in range(3))
    return (r > 150) & (g > 0.35 * r) & (g < 0.65 * r) & (b < 0.3 * r)


@pytest.fixture(scope="module")
def faulted(paper_formation, gl_ready):
    sc = cfg.from_dict({**cfg.to_dict(paper_formation), "faults": FAULTS})
    return simulate(sc, plant="simplified", duration=4.0)


@pytest.fixture(scope="module")
def frames(faulted):
    """(with the faults drawn, without), captions off."""
    kw = dict(fps=FPS, width=W, height=H, caption=False)
    return (list(video.render_frames(faulted, **kw)),
            list(video.render_frames(faulted, faults=False, **kw)))


def test_fault_marks_follow_the_records_fault_active(faulted):
    scene = VideoScene(faulted, fps=FPS, width=W, height=H)
    fm = scene.faults
    assert fm.patches.tolist() == [[-1.0, 0.5, -2.0, 0.5]]
    assert fm.joints.tolist() == [[1, 4]] and fm.pushes.tolist() == [[0, -1]]
    t = scene.times
    assert np.array_equal(fm.patch_on[:, 0], t >= 1.0 - 1e-9)
    assert np.array_equal(fm.joint_on[:, 0], t >= 2.0 - 1e-9)
    assert np.array_equal(fm.push_on[:, 0], (t >= 3.0 - 1e-9) & (t < 3.5 - 1e-9))
    assert fm.push_angle[0] == pytest.approx(np.pi / 2)
    assert fm.lines[0] == "faults: none active"
    assert fm.lines[_frame_of(2.4)] == "faults: ground c_t=2 c_n=20 · lock r2 j5"
    assert fm.lines[_frame_of(3.2)] == "faults: ground c_t=2 c_n=20 · lock r2 j5 · push r1 2 N"
    assert VideoScene(faulted, fps=FPS, width=W, height=H, faults=False).faults is None


def test_fault_texts_name_kind_robot_joint_and_size():
    from snake_mj.core.fault_config import FaultConfig

    assert fault_overlay.fault_text(FaultConfig(kind="noise", field="theta", sigma=0.1)) == \
        "noise all θ σ=0.1 rad"
    assert fault_overlay.fault_text(FaultConfig(kind="lock", robot=2, joint=5)) == "lock r2 j5"
    assert fault_overlay.fault_text(FaultConfig(kind="gain_loss", robot=1, gain=0.5)) == \
        "gain_loss r1 all joints ×0.5"
    assert fault_overlay.fault_text(FaultConfig(kind="stop", robot=3)) == "stop r3"
    assert fault_overlay.fault_text(FaultConfig(kind="delay", periods=3)) == "delay all 3 periods"


@pytest.mark.slow
def test_without_active_faults_the_frames_are_the_fault_free_ones(frames):
    """Before the first start_s the fault geoms are hidden: bit-identical to the drawing with
    the faults switched off (which builds the fault-free model of a record without faults)."""
    drawn, plain = frames
    for k in range(_frame_of(1.0)):
        assert np.array_equal(drawn[k], plain[k]), k
    assert not np.array_equal(drawn[_frame_of(1.2)], plain[_frame_of(1.2)])


@pytest.mark.slow
def test_the_ground_patch_is_drawn_while_active_and_not_before(frames):
    drawn, plain = frames
    before, on = _frame_of(0.8), _frame_of(1.2)
    assert _patch_px(drawn[before]).sum() == 0 and _patch_px(plain[on]).sum() == 0
    assert _patch_px(drawn[on]).sum() > 0.05 * W * H


@pytest.mark.slow
def test_the_locked_joint_is_marked_on_its_robot_while_active_not_before(frames):
    drawn, _ = frames
    assert _fault_px(drawn[_frame_of(1.8)]).sum() == 0
    f = drawn[_frame_of(2.4)]
    mag = np.argwhere(_fault_px(f))
    assert 4 <= len(mag) < 0.01 * W * H  # one marker: a few pixels, not a region
    ys, xs = np.nonzero(_orange_px(f))
    cy, cx = mag.mean(0)
    assert ys.min() - 3 <= cy <= ys.max() + 3 and xs.min() - 3 <= cx <= xs.max() + 3
    # the push adds its arrow, which goes with the push's end
    assert _fault_px(drawn[_frame_of(3.2)]).sum() > 3 * len(mag)
    assert _fault_px(drawn[_frame_of(3.8)]).sum() < 2 * len(mag)


@pytest.mark.slow
def test_the_caption_fault_line_changes_when_a_fault_starts(faulted):
    kw = dict(fps=FPS, width=W, height=H)
    cap = list(video.render_frames(faulted, **kw))
    bare = list(video.render_frames(faulted, caption=False, **kw))
    cp = caption.Captioner(caption.caption_spec(faulted.scenario, "simplified", faults=True),
                           W, H, t_end=4.0)
    band = slice(cp.top_h, cp.top_h + cp.line)
    a, b = _frame_of(1.8), _frame_of(2.4)
    # the band's text: the captioned frame minus the scene darkened under it
    ink_a = cap[a][band].astype(int) - (bare[a][band] >> 2)
    ink_b = cap[b][band].astype(int) - (bare[b][band] >> 2)
    assert np.abs(ink_a - ink_b).max() > 100


def test_the_fault_line_is_drawn_only_when_the_spec_has_faults(paper_formation):
    base = np.full((H, W, 3), 200, np.uint8)
    v = np.array([[0.1, -0.2, 0.19, 0.2]] * 3)
    plain = caption.Captioner(caption.caption_spec(paper_formation, "mujoco"), W, H, t_end=4.0)
    with_f = caption.Captioner(caption.caption_spec(paper_formation, "mujoco", faults=True),
                               W, H, t_end=4.0)
    ref = plain.draw(base.copy(), 1.0, v)
    assert np.array_equal(plain.draw(base.copy(), 1.0, v, "faults: lock r2 j5"), ref)
    a = with_f.draw(base.copy(), 1.0, v, "faults: none active")
    b = with_f.draw(base.copy(), 1.0, v, "faults: lock r2 j5")
    band = slice(with_f.top_h, with_f.top_h + with_f.line)
    assert not np.array_equal(a[band], b[band])
    outside = np.ones(H, bool)
    outside[band] = False
    assert np.array_equal(a[outside], ref[outside]) and np.array_equal(b[outside], ref[outside])


def test_the_transfer_caption_shows_both_plants_numbers(paper_formation):
    cap = caption.Captioner(caption.caption_spec(paper_formation, "mujoco"), 640, 480,
                            t_end=4.0, pair=("mj", "sim"))
    base = np.full((480, 640, 3), 200, np.uint8)
    mj = np.array([[0.1, -0.2, 0.19, 0.2]] * 3)
    a = cap.draw(base.copy(), 1.0, np.concatenate([mj, mj], -1))
    b = cap.draw(base.copy(), 1.0, np.concatenate([mj, mj + 0.5], -1))  # only the ghost's differ
    c = cap.draw(base.copy(), 1.0, np.concatenate([mj + 0.5, mj], -1))  # only MuJoCo's differ
    panel = slice(cap.panel_y, 480)
    assert not np.array_equal(a[panel], b[panel]) and not np.array_equal(a[panel], c[panel])
    assert not np.array_equal(b[panel], c[panel])


@pytest.mark.slow
def test_a_run_with_faults_gets_its_video_from_the_record_with_the_faults_drawn(
        paper_formation, gl_ready, tmp_path):
    """The run's video.mp4 (not streamed: the stream has no fault data) shows the joint marker
    once the lock acts (decoded, so colours are compared loosely)."""
    from helpers import decode_video
    from snake_mj.studies.run import OutputOptions, run

    data = cfg.to_dict(paper_formation)
    data["simulation"]["duration"] = 3.0
    sc = cfg.from_dict({**data, "faults": FAULTS[1:2]})
    res = run(sc, out=tmp_path / "out", plant="simplified",
              outputs=OutputOptions(rrd=False, figures=False, fps=FPS, size=(W, H)))
    assert res.ok
    _, fr = decode_video(tmp_path / "out" / "video.mp4")
    assert _fault_px(fr[_frame_of(1.8)]).sum() == 0 and _fault_px(fr[_frame_of(2.6)]).sum() > 0
