"""The envelope's judgement and majority rules at their edges, on rows built by hand: a value
exactly at a criterion's limit, a cell split evenly, the relative speed error against v_d, the
failed run's missing statistics, the sign of a gap and of a step error. Values in comments.
"""

from __future__ import annotations

import numpy as np
import pytest

from snake_mj.analysis import envelope as env


def _row(point=0, plant="mujoco", *, ct=0.01, vt=0.2, v_d=0.2, sync=None, done=True, **axes):
    """One robot (or three, with ``sync``), every robot with cross_track ``ct`` and v_t ``vt``."""
    n = 1 if sync is None else 3
    row = {"point": point, "plant": plant, "status": "completed" if done else "failed",
           "completed": done, "v_d": v_d, **{f"axis.{k}": v for k, v in axes.items()}}
    for i in range(1, n + 1):
        row[f"robot{i}.mean_last_10s.cross_track"] = ct if done else None
        row[f"robot{i}.mean_last_10s.vt"] = vt if done else None
        row[f"robot{i}.rms_last_10s.heading_err"] = 0.01 if done else None
    if sync is not None:
        row["formation.max_abs_sync_err_final"] = sync if done else None
    return row


def test_a_value_at_its_limit_misses_the_criterion():
    """"below this": |cross_track| = 0.15 m against cross_track_max = 0.15 m misses, 0.125 m
    meets; sync_err 0.05 m against sync_err_max 0.05 m misses, 0.0390625 m meets; v_t = v_d
    (vt_rel exactly 0) against vt_rel_max 0.25 meets, v_t = 0.1 (vt_rel = 0.5) misses."""
    c = env.Criteria(cross_track_max=0.15, sync_err_max=0.05, vt_rel_max=0.25)
    assert env.judge(_row(ct=0.15), c)["cross_track"] is False
    assert env.judge(_row(ct=-0.125), c)["cross_track"] is True
    assert env.judge(_row(sync=0.05), c)["sync_err"] is False
    assert env.judge(_row(sync=0.0390625), c)["sync_err"] is True
    assert env.judge(_row(vt=0.2), c)["vt"] is True and env.judge(_row(vt=0.1), c)["vt"] is False
    assert env.failed_criteria(_row(ct=0.15), c) == ["cross_track"]


def test_the_speed_error_is_relative_to_the_desired_speed():
    """v_t = 0.15 m/s against v_d = 0.2 m/s: |0.15 - 0.2| / 0.2 = 0.25 (relative to v_t it
    would be 1/3); v_t = 0.3: 0.5 (1/3 relative to v_t). Max over robots, sign dropped."""
    assert env.summary(_row(vt=0.15))["vt_rel"] == pytest.approx(0.25, rel=1e-12)
    assert env.summary(_row(vt=0.3))["vt_rel"] == pytest.approx(0.5, rel=1e-12)
    r = _row(sync=0.0)
    r["robot2.mean_last_10s.vt"] = 0.1                 # |0.1 - 0.2| / 0.2 = 0.5, the max
    assert env.summary(r)["vt_rel"] == pytest.approx(0.5, rel=1e-12)


def test_a_failed_run_misses_the_criteria_it_has_no_statistics_for():
    """A run that did not complete has no statistics: each criterion is missed (False), not
    unjudged (None); a single robot's sync_err is never judged."""
    j = env.judge(_row(done=False))
    assert j == {"completed": False, "sync_err": None, "cross_track": False, "vt": False}
    assert env.judge(_row(done=False, sync=0.0))["sync_err"] is False
    assert not env.transfers(_row(done=False))


def test_an_even_split_counts_as_transferring():
    """A cell of 2 points, 1 transferring, is a majority (at least half); 1 of 3 is not; an
    empty cell has none. Along an axis, levels (2 of 2), (1 of 2), (0 of 2) flip once, between
    the tie and the level where none transfers."""
    assert env.majority(2, 1) is True and env.majority(4, 2) is True
    assert env.majority(3, 1) is False and env.majority(0, 0) is None
    assert env.flips_1d([(2, 2, 0), (2, 1, 0), (2, 0, 0)]) == [(1, 2)]
    assert env.flip_edges(np.array([[1.0, 0.5, 0.0]])) == [("x", 0, 1)]


def test_a_boundary_through_a_tied_cell():
    """Axis a at 1, 2, 3 with axis b pooled (two points per level): at a = 2 one of the two
    misses cross_track (0.2 > 0.15), so the tie transfers and the flip is between 2 and 3,
    where both miss."""
    rows, p = [], 0
    for a, cts in ((1, (0.01, 0.01)), (2, (0.01, 0.2)), (3, (0.2, 0.2))):
        for b, ct in zip(("x", "y"), cts):
            rows.append(_row(p, a=a, b=b, ct=ct))
            p += 1
    la = env.levels("a", [1, 2, 3])
    assert env.along(rows, la, plant="mujoco") == [(2, 2, 0), (2, 1, 0), (2, 0, 0)]
    flips = env.boundaries(rows, [la], 0, plant="mujoco")
    assert [(f.low, f.high, f.transfers_low) for f in flips] == [("2", "3", True)]


def test_gap_and_step_error_signs():
    """gap = MuJoCo - simplified: cross_track 0.03 (MuJoCo) - 0.01 = +0.02. The step error of a
    quantity is summary(row) - summary(row*) with m* = m - step_error.m: cross_track 0.03 with
    step_error +0.001 gives m* = 0.029 and a step error of +0.001 (not -0.001)."""
    a, b = _row(plant="simplified", ct=0.01), _row(ct=0.03)
    assert env.gap(a, b)["cross_track"] == pytest.approx(0.02, rel=1e-9)
    b["step_error.robot1.mean_last_10s.cross_track"] = 0.001
    b["half_step_completed"] = True
    assert env.summary_step_error(b)["cross_track"] == pytest.approx(0.001, rel=1e-9)
