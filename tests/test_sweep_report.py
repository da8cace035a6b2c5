"""The envelope report of a sweep: envelope.md and figures/envelope_* from synthetic tables.

The rows are built here (no simulation): a 2-axis grid (an integer axis and a categorical one)
on both plants with MuJoCo failing in one corner, a single-robot sweep (no sync error), rows
with missing metrics (None and NaN, as a table reader gives them), convergence columns.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from snake_mj.analysis import envelope as env
from snake_mj.studies.sweep.report import markdown, planned_report_files, write_report

CRIT = {"completed": True, "sync_err_max": 0.05, "cross_track_max": 0.15, "vt_rel_max": 0.05}
LINKS = [6, 8, 10, 12]
FRICTION = ["viscous", "coulomb"]


def metric_row(point: int, plant: str, axes: dict, *, n_robots: int = 3, ct: float = 0.01,
               vt: float = 0.1, v_d: float = 0.1, sync: float = 0.01, heading: float = 0.02,
               done: bool = True, signal: str | None = None, t_fail: float | None = None,
               step: float | None = None) -> dict:
    """One table row as a sweep writes it; a failed run (``done`` False) has no statistics."""
    row = {"point": point, "key": f"k{point}{plant[0]}", "plant": plant,
           **{f"axis.{k}": v for k, v in axes.items()},
           "status": "completed" if done else "failed", "completed": done,
           "failure": None if done else f"{signal} over its limit", "failure_time_s": t_fail,
           "failure_signal": signal, "duration_s": 60.0, "wall_s": 1.0, "realtime_factor": 60.0,
           "v_d": v_d, "code_version": "0+test", "worker": "w:1", "error": None}
    for i in range(1, n_robots + 1):
        s = (-1) ** i * (1 + 0.1 * i)       # robots differ; signs differ (|.| is taken)
        row[f"robot{i}.mean_last_10s.cross_track"] = ct * s if done else None
        row[f"robot{i}.mean_last_10s.vt"] = vt * (1 + 0.01 * i) if done else None
        row[f"robot{i}.rms_last_10s.heading_err"] = heading * (1 + 0.1 * i) if done else None
        row[f"robot{i}.final.sync_err"] = sync * s if done else None
    row["formation.max_abs_sync_err_final"] = (sync * (1 + 0.1 * n_robots) if done and n_robots > 1
                                               else None)
    if step is not None and plant == "mujoco":
        for k in [k for k in row if k.startswith(("robot", "formation."))]:
            row[f"step_error.{k}"] = None if row[k] is None else step * row[k]
        row["half_step_completed"] = done
        row["half_step_wall_s"] = 2.0
    return row


def grid_rows(step: float | None = None) -> list[dict]:
    """4 x 2 grid; MuJoCo fails (joint torque) for coulomb at 10 and 12 links and misses
    cross_track for viscous at 12 links; the simplified plant transfers everywhere."""
    rows, p = [], 0
    for n in LINKS:
        for fr in FRICTION:
            ax = {"robot.n_links": n, "mujoco.friction": fr}
            rows.append(metric_row(p, "simplified", ax, ct=0.01 + 0.001 * p, vt=0.1 - 0.0002 * p))
            if fr == "coulomb" and n >= 10:
                rows.append(metric_row(p, "mujoco", ax, done=False, signal="joint torque",
                                       t_fail=12.5 + n, step=step))
            else:
                rows.append(metric_row(p, "mujoco", ax, ct=0.3 if n == 12 else 0.02 + 0.002 * p,
                                       vt=0.098, sync=0.02 + 0.001 * p, step=step))
            p += 1
    return rows


def grid_sweep(convergence: bool = False) -> dict:
    return {"name": "links_friction", "plants": ["simplified", "mujoco"],
            "design": {"kind": "grid", "size": 0, "seed": 0}, "criteria": CRIT,
            "axes": [{"key": "robot.n_links", "values": LINKS},
                     {"key": "mujoco.friction", "values": FRICTION}],
            "base_scenario": "name = \"x\"\n", "convergence": convergence}


def files_under(out: Path) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", data[16:24])


def md_table(md: str, header: str) -> list[dict[str, str]]:
    """The rows of the markdown table whose header row starts with ``| header``, as dicts."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {header}"))
    cols = [c.strip() for c in lines[start].strip("|").split("|")]
    out = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert len(cells) == len(cols), line
        out.append(dict(zip(cols, cells)))
    return out


# --------------------------------------------------------------------------------------------
# Files: exactly the planned ones, from the description only
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("convergence", [False, True])
def test_written_files_are_exactly_the_planned_ones(tmp_path, convergence):
    rows, sweep = grid_rows(step=0.01 if convergence else None), grid_sweep(convergence)
    planned = planned_report_files(sweep, "png")
    assert planned == planned_report_files(sweep, "png")
    written = write_report(rows, sweep, tmp_path)
    assert written == planned
    assert files_under(tmp_path) == set(planned)
    figs = [f for f in planned if f.startswith("figures/")]
    assert ("figures/envelope_step_error.png" in figs) is convergence
    assert "figures/envelope_map_axis1_axis2.png" in figs
    assert {"figures/envelope_axis1_robot.n_links.png", "figures/envelope_gap_axis2_mujoco.friction.png"} <= set(figs)
    md = (tmp_path / "envelope.md").read_text()
    assert md == markdown(rows, sweep, figures=figs)
    assert all(f"]({f})" in md for f in figs)                  # every figure linked


@pytest.mark.slow
def test_file_names_do_not_depend_on_the_results(tmp_path):
    sweep = grid_sweep()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert write_report([], sweep, tmp_path / "a") == planned_report_files(sweep)
    assert write_report(grid_rows()[:3], sweep, tmp_path / "b") == planned_report_files(sweep)
    assert files_under(tmp_path / "a") == files_under(tmp_path / "b") == set(planned_report_files(sweep))


def test_many_axes_and_one_plant_and_other_formats():
    axes = [{"key": f"gains.k_{n}", "values": [1.0, 2.0]} for n in ("p", "d", "theta", "z0", "z1")]
    sweep = {"name": "s", "plants": ["mujoco"], "criteria": CRIT, "axes": axes}
    files = planned_report_files(sweep, "svg")
    assert len([f for f in files if "_axis" in f and "map" not in f]) == 5    # no gap: one plant
    assert not any("gap" in f for f in files)
    maps = [f for f in files if "map" in f]
    assert len(maps) == 6 and "figures/envelope_map_axis3_axis4.svg" in maps   # first 4 axes
    one = planned_report_files({**sweep, "axes": axes[:1], "plants": ["simplified", "mujoco"]}, "pdf")
    assert one == ["envelope.md", "figures/envelope_axis1_gains.k_p.pdf",
                   "figures/envelope_gap_axis1_gains.k_p.pdf"]
    with pytest.raises(ValueError, match="figure format"):
        planned_report_files(sweep, "jpg")


@pytest.mark.slow
def test_figures_are_images_of_the_expected_size(tmp_path):
    write_report(grid_rows(step=0.02), grid_sweep(True), tmp_path)
    fig = tmp_path / "figures"
    assert png_size(fig / "envelope_axis1_robot.n_links.png") == (960, 1200)      # 8 x 10 in
    assert png_size(fig / "envelope_gap_axis2_mujoco.friction.png") == (960, 1200)
    assert png_size(fig / "envelope_map_axis1_axis2.png") == (1224, 600)          # 10.2 x 5 in
    assert png_size(fig / "envelope_step_error.png") == (960, 780)                # 8 x 6.5 in
    for p in fig.iterdir():
        assert p.stat().st_size > 20_000, p                                       # drawn, not blank


# --------------------------------------------------------------------------------------------
# envelope.md
# --------------------------------------------------------------------------------------------


def test_md_names_failed_points_with_their_signal_and_criteria():
    md = markdown(grid_rows(), grid_sweep())
    table = md_table(md, "point | `robot.n_links` | `mujoco.friction` | plant")
    rows = {(r["point"], r["plant"]): r for r in table}
    assert len(rows) == 16
    for p, n in ((5, 10), (7, 12)):                         # coulomb at 10 and 12 links
        r = rows[(str(p), "mujoco")]
        assert r["status"] == "failed" and r["transfers"] == "no"
        assert r["failure"] == f"joint torque at {12.5 + n:.2f} s"
        assert r["misses"] == "completed, sync_err, cross_track, vt"
    r = rows[("6", "mujoco")]                               # viscous, 12 links: too far off
    assert (r["status"], r["transfers"], r["misses"]) == ("completed", "no", "cross_track")
    assert all(rows[(str(p), "simplified")]["transfers"] == "yes" for p in range(8))
    assert "| mujoco | joint torque | 2 | 22.50 – 23.50 – 24.50 | 5, 7 |" in md
    assert "| mujoco | cross_track | 1 | 6 |" in md
    counts = {r["plant"]: list(r.values())[1:] for r in md_table(md, "plant | points")}
    assert counts["mujoco"] == ["8", "6", "2", "0", "5", "3"]
    assert counts["simplified"][4:] == ["8", "0"]
    assert "5 points transfer on both, 3 on the simplified plant only" in md
    assert "mujoco.friction: transfers at viscous, does not at coulomb (robot.n_links=10)" in md
    assert "robot.n_links: transfers at 10, does not at 12 (mujoco.friction=viscous)" in md
    assert "| 10 | 2 / 2 | 1 / 2 |" in md                    # per value, over the friction axis


def test_md_gap_numbers_are_mujoco_minus_simplified():
    rows = grid_rows()
    md = markdown(rows, grid_sweep())
    table = md_table(md, "point | `robot.n_links` | `mujoco.friction` | Δ sync_err")
    assert [r["point"] for r in table] == [str(p) for p in range(8)]
    by = {(r["point"], r["plant"]): r for r in rows}

    def own_summary(r):   # the criteria's definitions, written out again
        if not r["completed"]:
            return None
        ids = (1, 2, 3)
        return [r["formation.max_abs_sync_err_final"],
                max(abs(r[f"robot{i}.mean_last_10s.cross_track"]) for i in ids),
                max(abs(r[f"robot{i}.mean_last_10s.vt"] - r["v_d"]) / r["v_d"] for i in ids),
                max(r[f"robot{i}.rms_last_10s.heading_err"] for i in ids)]

    checked = 0
    for cells in table:
        p = int(cells["point"])
        a, b = own_summary(by[(p, "simplified")]), own_summary(by[(p, "mujoco")])
        for k, q in enumerate(("sync_err", "cross_track", "vt_rel", "heading_rms")):
            cell = cells[f"Δ {q}"]
            if b is None:
                assert cell == "—"
                continue
            assert float(cell) == pytest.approx(b[k] - a[k], rel=1e-3, abs=1e-12)
            checked += 1
    assert checked == 6 * 4
    summary = {r["quantity"]: r for r in md_table(md, "quantity | unit | points | median | min")}
    ct_gaps = [own_summary(by[(p, "mujoco")])[1] - own_summary(by[(p, "simplified")])[1]
               for p in range(8) if by[(p, "mujoco")]["completed"]]
    assert float(summary["cross_track"]["max"]) == pytest.approx(max(ct_gaps), rel=1e-3)
    assert float(summary["cross_track"]["median"]) == pytest.approx(float(np.median(ct_gaps)), rel=1e-3)


def test_md_step_errors_against_the_gap():
    """step_error.m = 0.6 m for every MuJoCo metric, so a quantity's step error is 0.6 of its
    MuJoCo value; the cross-track gap is half the MuJoCo value except at point 6 (0.39 against
    0.0208), so the step error exceeds the gap at points 0-4 only."""
    rows = grid_rows(step=0.6)
    md = markdown(rows, grid_sweep(True))
    assert "## Physics-step error against the transfer gap" in md
    table = {r["quantity"]: r for r in md_table(md, "quantity | unit | points | median step error")}
    ct = table["cross_track"]
    assert ct["points"] == "6"                               # the 6 completed MuJoCo points
    assert float(ct["max step error (abs)"]) == pytest.approx(0.6 * 0.3 * 1.3, rel=1e-3)
    assert ct["points: step error ≥ gap (abs)"] == "5"
    assert "- cross_track: points 0, 1, 2, 3, 4\n" in md
    assert "the half-step run did not complete at points 5, 7" in md
    assert "## Physics-step error" not in markdown(grid_rows(), grid_sweep())


@pytest.mark.slow
def test_single_robot_sweep_without_sync_err_and_missing_values(tmp_path):
    """One robot: no sync criterion, no sync column values; NaN cells and numpy scalars (a
    table reader's) read like None and plain numbers."""
    rows = []
    for p, v in enumerate([0.05, 0.1, 0.2]):
        for plant in ("simplified", "mujoco"):
            r = metric_row(p, plant, {"formation.v_d": np.float64(v)}, n_robots=1, v_d=v,
                           vt=v * (1.2 if (plant, p) == ("mujoco", 2) else 1.0),
                           done=not (plant == "mujoco" and p == 0),
                           signal="divergence" if plant == "mujoco" and p == 0 else None)
            r = {k: (float("nan") if x is None and k != "failure_signal" else x) for k, x in r.items()}
            r["completed"] = np.bool_(r["completed"])
            r["point"] = np.int64(r["point"])
            rows.append(r)
    sweep = {"name": "single", "plants": ["simplified", "mujoco"], "criteria": CRIT,
             "axes": [{"key": "formation.v_d", "values": [0.05, 0.1, 0.2]}]}
    assert write_report(rows, sweep, tmp_path) == planned_report_files(sweep)
    md = (tmp_path / "envelope.md").read_text()
    table = md_table(md, "point | `formation.v_d` | plant")
    misses = {(r["point"], r["plant"]): r["misses"] for r in table}
    assert misses[("0", "mujoco")] == "completed, cross_track, vt"     # no sync criterion
    assert misses[("2", "mujoco")] == "vt"                             # 20 % too fast
    assert misses[("1", "mujoco")] == "" and len(table) == 6
    assert all(r["sync_err [m]"] == "—" for r in table)
    assert {r["failure"] for r in table} == {"", "divergence"}
    assert "formation.v_d [m/s]" in md
    assert png_size(tmp_path / "figures/envelope_axis1_formation.v_d.png") == (960, 1200)


@pytest.mark.slow
def test_random_design_bins_a_continuous_axis(tmp_path):
    rng = np.random.default_rng(3)
    rows = []
    for p in range(40):
        ax = {"robot.c_n": float(rng.uniform(2, 20)), "mujoco.friction": FRICTION[p % 2],
              "formation.v_d": float(rng.uniform(0.05, 0.2))}
        rows.append(metric_row(p, "mujoco", ax, ct=0.3 if ax["robot.c_n"] < 5 else 0.02,
                               v_d=ax["formation.v_d"], vt=ax["formation.v_d"]))
    sweep = {"name": "r", "plants": ["mujoco"], "criteria": CRIT,
             "design": {"kind": "lhs", "size": 40, "seed": 3},
             "axes": [{"key": "robot.c_n", "low": 2.0, "high": 20.0, "scale_of": "robot.c_t", "log": True},
                      {"key": "mujoco.friction", "values": FRICTION},
                      {"key": "formation.v_d", "low": 0.05, "high": 0.2}]}
    written = write_report(rows, sweep, tmp_path)
    assert written == planned_report_files(sweep) and len(written) == 1 + 3 + 3   # md, axes, maps
    assert files_under(tmp_path) == set(written)
    md = (tmp_path / "envelope.md").read_text()
    assert "robot.c_n / robot.c_t [-]" in md and "8 bins in the report" in md
    assert "lhs, 40 points, seed 3" in md
    # log bins from the declared low to high: 2 .. 20 in 8 equal ratios
    assert "| 2–2.67 |" in md and "| 15–20 |" in md
    assert "mujoco, pooled over the other axes: the majority flips between 3.56–4.74 and 4.74–6.32" in md
    assert markdown(rows, sweep).startswith("# Envelope: r\n")


# --------------------------------------------------------------------------------------------
# The analysis: boundaries, maps, levels, gaps, step errors, judge and summary
# --------------------------------------------------------------------------------------------


def test_flip_edges_on_a_known_pattern():
    f = np.array([[1.0, 1.0, 0.0],
                  [1.0, 0.4, np.nan],
                  [0.5, 0.0, 0.0]])
    edges = set(env.flip_edges(f))
    assert edges == {("x", 0, 1),        # 1 | 0 in the top row
                     ("x", 1, 0),        # 1 | 0.4 in the middle row
                     ("y", 0, 1),        # 1 above 0.4
                     ("x", 2, 0)}        # 0.5 (counts as transferring) | 0
    assert env.flip_edges(np.ones((2, 2))) == []


def test_grid_and_boundaries_on_the_grid_sweep():
    rows = grid_rows()
    c = env.Criteria(**CRIT)
    lx = env.levels("robot.n_links", [r["axis.robot.n_links"] for r in rows], declared=LINKS)
    ly = env.levels("mujoco.friction", [r["axis.mujoco.friction"] for r in rows], declared=FRICTION)
    assert ly.categorical and ly.labels == ("viscous", "coulomb") and not lx.categorical
    g = env.grid(rows, lx, ly, plant="mujoco", criteria=c)
    np.testing.assert_array_equal(g.fraction, [[1, 1, 1, 0], [1, 1, 0, 0]])
    np.testing.assert_array_equal(g.n_failed, [[0, 0, 0, 0], [0, 0, 1, 1]])
    assert np.isnan(g.value[1, 2]) and g.value[0, 3] == pytest.approx(0.3 * 1.3)
    assert set(env.flip_edges(g.fraction)) == {("x", 0, 2), ("x", 1, 1), ("y", 0, 2)}
    flips = env.boundaries(rows, [lx, ly], 0, plant="mujoco", criteria=c)
    assert [(f.fixed, f.low, f.high, f.transfers_low) for f in flips] == [
        ((("mujoco.friction", "viscous"),), "10", "12", True),
        ((("mujoco.friction", "coulomb"),), "8", "10", True)]
    assert env.boundaries(rows, [lx, ly], 0, plant="simplified", criteria=c) == []
    assert env.along(rows, lx, plant="mujoco", criteria=c) == [(2, 2, 0), (2, 2, 0), (2, 1, 1), (2, 0, 1)]
    assert env.flips_1d([(2, 2, 0), (0, 0, 0), (2, 0, 0), (1, 1, 0)]) == [(0, 2), (2, 3)]


def test_error_rows_are_not_judged():
    r = metric_row(0, "mujoco", {"robot.n_links": 6}, done=False)
    r.update(status="error", failure_signal="worker")
    assert env.verdict(r) is None and env.transfers(r) is False
    assert env.along([r], env.levels("robot.n_links", [6]), plant="mujoco") == [(0, 0, 0)]


def test_levels_order_bins_and_index():
    lv = env.levels("a", [3, 1.0, 2, 1, None, float("nan")])
    assert lv.labels == ("1", "2", "3") and lv.index(np.int64(2)) == 1 and lv.index(None) is None
    cat = env.levels("b", ["coulomb", "viscous"], declared=["viscous", "coulomb", "ice"])
    assert cat.labels == ("viscous", "coulomb", "ice") and cat.x("coulomb") == 1.0
    flags = env.levels("c", [True, False, np.bool_(True)])
    assert flags.categorical and flags.labels == ("True", "False")
    binned = env.levels("d", list(np.linspace(1.0, 100.0, 50)), log=True)
    assert binned.edges is not None and len(binned) == env.BINS and binned.log
    assert binned.index(1.0) == 0 and binned.index(100.0) == env.BINS - 1
    assert binned.index(12.0) == 4 and binned.index(9.0) == 3 and binned.index(500.0) is None


def test_gap_and_summary_step_error():
    a = metric_row(0, "simplified", {}, ct=0.01, vt=0.1)
    b = metric_row(0, "mujoco", {}, ct=0.03, vt=0.09, step=0.1)
    g = env.gap(a, b)
    assert g["cross_track"] == pytest.approx(0.03 * 1.3 - 0.01 * 1.3)
    assert g["vt_rel"] == pytest.approx(abs(0.09 * 1.01 - 0.1) / 0.1 - 0.03)
    assert env.gaps([a, b]) == {0: g} and env.gaps([a]) == {}
    e = env.summary_step_error(b)          # m* = 0.9 m for every metric
    assert e["cross_track"] == pytest.approx(0.1 * 0.03 * 1.3)
    assert e["sync_err"] == pytest.approx(0.1 * 0.01 * 1.3)
    assert env.summary_step_error(a) is None
    assert env.has_step_errors([a, b]) and not env.has_step_errors([a])
    b["step_error.robot2.mean_last_10s.cross_track"] = None     # no estimate for one robot
    assert env.summary_step_error(b)["cross_track"] is None


def test_summary_and_judge():
    one = metric_row(0, "mujoco", {}, n_robots=1, ct=0.01, vt=0.2, v_d=0.2)
    s = env.summary(one)
    assert s["sync_err"] is None and s["cross_track"] == pytest.approx(0.011)
    assert s["vt_rel"] == pytest.approx(0.01)          # |0.2 * 1.01 - 0.2| / 0.2: uses v_d
    j = env.judge(one, env.Criteria())
    assert j == {"completed": True, "sync_err": None, "cross_track": True, "vt": True}
    assert env.transfers(one)
    slow = {**one, "v_d": 0.1}                          # the same speed against another v_d
    assert env.summary(slow)["vt_rel"] == pytest.approx(1.02)
    assert env.failed_criteria(slow) == ["vt"]
    failed = metric_row(1, "mujoco", {}, done=False, signal="joint torque")
    assert env.failed_criteria(failed) == ["completed", "sync_err", "cross_track", "vt"]
    # a completed run with one statistic missing is not judged on it
    partial = {**metric_row(2, "mujoco", {}), "robot1.mean_last_10s.cross_track": None}
    assert env.judge(partial)["cross_track"] is None and env.transfers(partial)
    loose = env.Criteria(completed=False, cross_track_max=1.0)
    assert env.judge(failed, loose)["completed"] is None
    trio = metric_row(3, "mujoco", {}, sync=0.05)      # 0.05 * 1.3 > 0.05
    assert env.failed_criteria(trio) == ["sync_err"]
    assert math.isclose(env.summary(trio)["heading_rms"], 0.02 * 1.3)


def test_failed_runs_have_no_gap_or_step_error():
    """A run that diverged has statistics of its divergence (1e194 m here, as the simplified
    plant gives at N = 4): no transfer gap and no step error is taken from them."""
    from snake_mj.analysis.envelope import gap, summary_step_error
    ok = {"completed": True, "status": "completed", "v_d": 0.2,
          "robot1.mean_last_10s.cross_track": 0.01, "robot1.mean_last_10s.vt": 0.2,
          "robot1.rms_last_10s.heading_err": 0.1}
    diverged = dict(ok, completed=False, status="failed",
                    **{"robot1.mean_last_10s.cross_track": 2.6e192})
    assert set(gap(diverged, ok).values()) == {None}
    assert gap(ok, dict(ok, **{"robot1.mean_last_10s.cross_track": 0.03}))["cross_track"] == \
        pytest.approx(0.02)
    with_se = dict(ok, **{"step_error.robot1.mean_last_10s.cross_track": 0.001},
                   half_step_completed=False)
    assert set(summary_step_error(with_se).values()) == {None}
    assert summary_step_error(dict(with_se, half_step_completed=True))["cross_track"] == \
        pytest.approx(0.001)
