"""`snake-mj transfer`: one scenario on both plants, side by side."""

from __future__ import annotations

import json
from pathlib import Path

from snake_mj import cli

ROOT = Path(__file__).resolve().parents[1]


def test_transfer_writes_table_json_and_overlays(tmp_path):
    out = tmp_path / "tr"
    assert cli.main(["transfer", str(ROOT / "experiments" / "paper_formation.toml"),
                     "--duration", "3", "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "transfer.json").read_text())
    assert data["completed"] == {"simplified": True, "mujoco": True}
    row = data["metrics"]["robot2.final.vt"]
    assert row["difference"] == row["mujoco"] - row["simplified"]
    assert row["simplified"] != row["mujoco"]                 # two different plants ran
    keys = set(data["metrics"])
    for j in (1, 2, 3):
        assert f"robot{j}.mean_last_10s.vt" in keys and f"robot{j}.final.sync_err" in keys
    md = (out / "transfer.md").read_text()
    assert "| robot1.final.cross_track |" in md and "viscous" in md
    plots = sorted(p.name for p in (out / "figures").glob("transfer_*.png"))
    assert plots == sorted(["transfer_paths.png", "transfer_theta.png", "transfer_vt.png",
                            "transfer_lambda_dot.png", "transfer_phi_o.png",
                            "transfer_cross_track.png", "transfer_sync_err.png"])
    assert (out / "timeseries_simplified.npz").exists() and (out / "timeseries_mujoco.npz").exists()


def test_transfer_bad_config_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[mujoco]\nfriction = \"ice\"\n")
    out = tmp_path / "tr"
    assert cli.main(["transfer", str(bad), "--out", str(out)]) == 2
    assert "mujoco.friction" in capsys.readouterr().err
    assert not out.exists()


def test_overlays_draw_a_run_stopped_before_its_first_sample(tmp_path, paper_formation):
    """A MuJoCo run interrupted (or failed) before its first sample has no signals at all: the
    overlays still draw the other run (SIGTERM at that moment once ended `transfer` in a
    KeyError traceback instead of writing what ran)."""
    import numpy as np

    from snake_mj.presentation.figures.overlays import overlay_files, plot_overlays
    from snake_mj.simulation.record import RunRecord
    from snake_mj.simulation.runner import simulate
    simplified = simulate(paper_formation, plant="simplified", duration=0.5)
    empty = RunRecord(paper_formation, "mujoco", np.zeros(0), {}, {"completed": False})
    paths = plot_overlays(simplified, empty, tmp_path)
    assert [p.name for p in paths] == overlay_files() and all(p.stat().st_size > 0 for p in paths)
