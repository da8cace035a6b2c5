"""How a run ended (``outcome``, snake_mj.analysis.envelope.outcome): on records built by hand
(each mode, each threshold), on sweep rows (with and without the evidence columns), in the
report, and on short real runs that show each mode (docs/transfer_envelope.md, *Outcomes*)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from snake_mj import cli
from snake_mj.analysis import envelope as env
from snake_mj.analysis.metrics import compute_metrics, flatten
from snake_mj.core import config as cfg
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import RunFailed, simulate
from snake_mj.studies.sweep.report import markdown
from snake_mj.studies.sweep.table import to_arrow
from snake_mj.studies.sweep.task import Task, run_task, with_outcome

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "experiments" / "paper_formation.toml"
SINGLE = ROOT / "experiments" / "paper_single.toml"
DT = 0.01


# --------------------------------------------------------------------------------------------
# Records built by hand
# --------------------------------------------------------------------------------------------

def _triangle() -> cfg.Scenario:
    robots = [{"id": 1, "y_path": 1.0, "offset_x": 0.0}, {"id": 2, "y_path": 0.0, "offset_x": 1.0},
              {"id": 3, "y_path": -1.0, "offset_x": 0.0}]
    return cfg.Scenario().replace(**{"formation.robots": robots})


def record(duration: float = 20.0, *, plant: str = "mujoco", failed: str | None = None,
           vt: float | None = None, cross_track: float = 0.01, sync: float = 0.001,
           burst_at: float | None = None, burst: float = 150.0, heading_at: float | None = None,
           heading: float = 2.0) -> RunRecord:
    """A triangle's record: v_t = v_d, small errors, λ̇ = 7 rad/s and a heading error of 0.1 rad,
    except robot 2's |λ̇| = ``burst`` from ``burst_at`` and robot 3's |θ − θ_ref| = ``heading``
    from ``heading_at``; ``failed``: the failure signal at the last sample."""
    sc = _triangle()
    t = np.round(np.arange(0.0, duration + DT / 2, DT), 9)
    ones = np.ones((len(t), 3))
    lam = 7.0 * ones
    he = 0.1 * ones
    if burst_at is not None:
        lam[t >= burst_at - 1e-9, 1] = -burst   # the sign does not matter
    if heading_at is not None:
        he[t >= heading_at - 1e-9, 2] = heading
    signals = {"vt": (sc.formation.v_d if vt is None else vt) * ones,
               "cross_track": cross_track * ones, "sync_err": sync * ones,
               "lambda_dot": lam, "heading_err": he}
    meta = {"completed": failed is None, "wall_s": 1.0}
    if failed is not None:
        meta.update(failure=f"run diverged: {failed}", failure_time_s=float(t[-1]),
                    failure_signal=failed)
    return RunRecord(sc, plant, t, signals, meta)


def outcome_of(rec: RunRecord) -> str:
    return compute_metrics(rec)["outcome"]


def test_completed_records_transfer_or_miss_their_first_criterion():
    assert outcome_of(record()) == "transfers"
    assert outcome_of(record(sync=0.2)) == "misses_sync"
    assert outcome_of(record(sync=0.2, cross_track=0.5, vt=0.1)) == "misses_sync"   # the first
    assert outcome_of(record(cross_track=0.5, vt=0.1)) == "misses_cross_track"
    assert outcome_of(record(vt=0.1)) == "misses_speed"
    assert outcome_of(record(cross_track=-0.149)) == "transfers"   # |.|, below the limit
    # a completed run is judged on the criteria alone, a λ̇ burst or a heading loss in it aside
    assert outcome_of(record(burst_at=0.5, heading_at=1.0)) == "transfers"


def test_failed_records_by_their_evidence():
    s = env.STARTUP_S
    assert outcome_of(record(3.0, failed="joint torque", burst_at=0.8)) == "startup_runaway"
    assert outcome_of(record(3.0, failed="joint torque", burst_at=s)) == "startup_runaway"
    assert outcome_of(record(5.0, failed="joint torque", burst_at=s + DT)) == "late_divergence"
    assert outcome_of(record(5.0, failed="joint torque", burst_at=1.2, heading_at=1.0)) == "heading_loss"
    assert outcome_of(record(5.0, failed="joint torque", heading_at=3.0)) == "heading_loss"
    # the heading lost after the burst: the burst came first
    assert outcome_of(record(3.0, failed="joint torque", burst_at=0.8, heading_at=0.9)) == "startup_runaway"
    assert outcome_of(record(3.0, failed="mujoco state")) == "diverged"
    # the same record on the simplified plant: its own divergence, whatever the evidence says
    assert outcome_of(record(3.0, plant="simplified", failed="simplified state",
                             burst_at=0.5)) == "simplified_diverged"
    assert outcome_of(record(3.0, failed="exception (ValueError)", burst_at=0.5)) == "exception"
    assert outcome_of(record(3.0, failed="controller signals")) == "exception"
    assert outcome_of(record(3.0, failed="interrupted")) == "interrupted"


def test_thresholds_are_strict_and_read_every_robot():
    at = env.LAMBDA_DOT_BURST
    m = compute_metrics(record(3.0, failed="joint torque", burst_at=0.5, burst=at))
    assert m["lambda_dot_burst_s"] is None and m["outcome"] == "diverged"   # |λ̇| = limit: no burst
    m = compute_metrics(record(3.0, failed="joint torque", burst_at=0.5, burst=at * 1.001))
    assert m["lambda_dot_burst_s"] == pytest.approx(0.5) and m["outcome"] == "startup_runaway"
    m = compute_metrics(record(3.0, failed="joint torque", heading_at=0.7, heading=-math.pi / 2))
    assert m["heading_loss_s"] is None                                      # |θ − θ_ref| = limit
    m = compute_metrics(record(3.0, failed="joint torque", heading_at=0.7, heading=-1.6))
    assert m["heading_loss_s"] == pytest.approx(0.7) and m["outcome"] == "heading_loss"


def test_metrics_json_keeps_the_outcome_out_of_the_numbers():
    """The regression harness compares the flattened numbers: the outcome and its evidence
    are top-level keys, not flattened (and metrics.json stays JSON)."""
    m = compute_metrics(record(3.0, failed="joint torque", burst_at=0.8))
    assert list(m)[list(m).index("completed") + 1] == "outcome"
    assert all(k.startswith(("robot", "formation.")) for k in flatten(m))
    assert json.loads(json.dumps(m))["lambda_dot_burst_s"] == pytest.approx(0.8)


def test_a_record_without_the_signals_has_no_evidence():
    rec = record(3.0, failed="joint torque")
    del rec.signals["lambda_dot"], rec.signals["heading_err"]
    m = compute_metrics(rec)
    assert (m["lambda_dot_burst_s"], m["heading_loss_s"], m["outcome"]) == (None, None, "diverged")


# --------------------------------------------------------------------------------------------
# Rows: the sweep's criteria, tables without the evidence columns, the report
# --------------------------------------------------------------------------------------------

def _row(rec: RunRecord, point: int = 0, n: int = 6) -> dict:
    m = compute_metrics(rec)
    return {"point": point, "plant": rec.plant, "axis.robot.n_links": n,
            "status": "completed" if m["completed"] else "failed", "completed": m["completed"],
            "failure_signal": m["failure_signal"], "failure_time_s": m["failure_time_s"],
            "v_d": rec.scenario.formation.v_d, "outcome": m["outcome"],
            **{k: m[k] for k in env.EVIDENCE}, **flatten(m)}


def test_rows_judged_on_the_sweeps_criteria_and_old_tables():
    row = _row(record(cross_track=0.1))
    assert env.outcome(row) == "transfers"
    strict = env.Criteria(cross_track_max=0.05)
    assert with_outcome(row, strict)["outcome"] == "misses_cross_track"
    failed = _row(record(3.0, failed="joint torque", burst_at=0.8))
    old = {k: v for k, v in failed.items() if k not in (*env.EVIDENCE, "outcome")}
    assert env.outcome(failed) == "startup_runaway" and env.outcome(old) is None
    # what an old table's row still says without the evidence
    assert env.outcome({**old, "plant": "simplified", "failure_signal": "simplified state"}) == \
        "simplified_diverged"
    assert env.outcome({"status": "error", "completed": False}) == "error"
    # the columns' types: the outcome is text, the evidence numbers (null: never)
    table = to_arrow([failed, _row(record())])
    assert str(table.schema.field("outcome").type) == "string"
    assert table.column("heading_loss_s").to_pylist() == [None, None]


def test_report_counts_outcomes_per_axis_value_and_dashes_without_evidence():
    rows = [_row(record(3.0, failed="joint torque", burst_at=0.8), 0, 6),
            _row(record(5.0, failed="joint torque", heading_at=3.0), 1, 8),
            _row(record(), 2, 8)]
    old = {k: v for k, v in rows[0].items() if k not in (*env.EVIDENCE, "outcome")}
    sweep = {"name": "t", "plants": ["mujoco"], "axes": [{"key": "robot.n_links", "values": [6, 8]}]}
    md = markdown(rows, sweep)
    section = md[md.index("## Outcomes"):md.index("## Where")]
    assert "| mujoco | 1 | 1 | 1 |" in section                     # transfers, heading, runaway
    assert "| 6 | mujoco | 0 | 0 | 1 |" in section and "| 8 | mujoco | 1 | 1 | 0 |" in section
    assert "| failed | no | startup_runaway |" in md[md.index("## Points"):]
    md = markdown([old, *rows[1:]], sweep)
    section = md[md.index("## Outcomes"):md.index("## Where")]
    assert "`—`" in section and "no evidence columns" in section


# --------------------------------------------------------------------------------------------
# Real runs, one per mode (short; the cheapest scenario found for each)
# --------------------------------------------------------------------------------------------

def _run(path: Path, plant: str, duration: float, **keys) -> dict:
    sc = cfg.load(path).replace(**{"simulation.duration": duration, **keys})
    try:
        rec = simulate(sc, plant=plant, link_poses=False)
    except RunFailed as exc:
        rec = exc.record
    return compute_metrics(rec)


REAL = [
    # N = 10 triangle on MuJoCo, the design point: transfers (60 s, the criteria's window)
    ("transfers", FORMATION, "mujoco", 60.0, {}),
    # the triangle on the simplified plant after 12 s: the formation has not synchronised yet
    ("misses_sync", FORMATION, "simplified", 12.0, {}),
    # one robot 1 m off its path after 12 s: still converging to it (no sync criterion)
    ("misses_cross_track", SINGLE, "simplified", 12.0, {}),
    # one robot on its path after 3 s: the speed still rising to v_d
    ("misses_speed", SINGLE, "simplified", 3.0,
     {"formation.robots": [{"id": 1, "y_path": 0.0}]}),
    # N = 7 on MuJoCo: λ̇ bursts at 0.86 s, joint torque at 0.94 s
    ("startup_runaway", FORMATION, "mujoco", 2.0, {"robot.n_links": 7}),
    # v_d = 0.1: robot 1 turns past π/2 at 2.05 s, λ̇ bursts at 2.41 s, joint torque at 2.42 s
    ("heading_loss", FORMATION, "mujoco", 4.0, {"formation.v_d": 0.1}),
    # N = 7, v_d = 0.05: heading kept, robot 1's λ̇ bursts at 17.8 s
    ("late_divergence", FORMATION, "mujoco", 20.0, {"robot.n_links": 7, "formation.v_d": 0.05}),
    # N = 4 on the simplified plant: its own state diverges at 4.32 s
    ("simplified_diverged", FORMATION, "simplified", 6.0, {"robot.n_links": 4}),
]


@pytest.mark.parametrize("want, path, plant, duration, keys", REAL, ids=[r[0] for r in REAL])
def test_a_real_run_shows_each_mode(want, path, plant, duration, keys):
    m = _run(path, plant, duration, **keys)
    assert m["outcome"] == want, {k: m[k] for k in ("failure_time_s", "failure_signal",
                                                    *env.EVIDENCE)}


def test_real_evidence_of_the_startup_runaway_and_the_heading_loss():
    m = _run(FORMATION, "mujoco", 2.0, **{"robot.n_links": 7})
    assert m["lambda_dot_burst_s"] < m["failure_time_s"] < 1.0 and m["heading_loss_s"] is None
    m = _run(FORMATION, "mujoco", 4.0, **{"formation.v_d": 0.1})
    assert m["heading_loss_s"] + 0.2 < m["lambda_dot_burst_s"] <= m["failure_time_s"]


def test_a_sweep_row_carries_the_outcome_and_its_evidence():
    sc = cfg.load(FORMATION).replace(**{"simulation.duration": 2.0, "robot.n_links": 7})
    row = run_task(Task.make(0, "mujoco", sc, {"robot.n_links": 7}))
    assert row["status"] == "failed" and row["outcome"] == "startup_runaway"
    assert row["lambda_dot_burst_s"] == pytest.approx(0.86, abs=0.02) and row["heading_loss_s"] is None
    assert env.outcome(row) == "startup_runaway"


def _n7(tmp_path: Path) -> Path:
    path = tmp_path / "n7.toml"
    path.write_text(cfg.dumps_toml(cfg.load(FORMATION).replace(**{"robot.n_links": 7})),
                    encoding="utf-8")
    return path


def test_metrics_json_of_a_run_holds_the_outcome(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", str(_n7(tmp_path)), "--plant", "mujoco", "--duration", "2",
                     "--out", str(out), "--quiet"]) == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["outcome"] == "startup_runaway" and m["lambda_dot_burst_s"] == pytest.approx(0.86, abs=0.02)


def test_transfer_prints_and_writes_each_plants_outcome(tmp_path, capsys):
    """N = 7 for 2 s: the simplified plant completes (but has not synchronised), MuJoCo runs
    away at start-up."""
    out = tmp_path / "tr"
    assert cli.main(["transfer", str(_n7(tmp_path)), "--duration", "2", "--out", str(out)]) == 1
    printed = capsys.readouterr().out
    assert "outcome: simplified misses_sync, mujoco startup_runaway" in printed
    data = json.loads((out / "transfer.json").read_text())
    assert data["outcome"] == {"simplified": "misses_sync", "mujoco": "startup_runaway"}
    md = (out / "transfer.md").read_text()
    assert "Outcome: simplified `misses_sync`, mujoco `startup_runaway`" in md
