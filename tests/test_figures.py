"""Figures: drawn from a RunRecord only, valid PNGs, re-plotted without simulating."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from snake_mj.core import config as cfg
from snake_mj.presentation import figures
from snake_mj.studies import paper_figures as paper
from snake_mj.simulation import runner
from snake_mj.cli import main
from snake_mj.simulation.record import RunRecord

ROOT = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RUN_STEMS = [stem for stem, _ in figures.RUN_FIGURES]
PAPER_FILES = [f"fig{n:02d}_{s}.png" for n, s in
               [(3, "joint_errors"), (4, "heading"), (5, "velocities"), (6, "gait"),
                (7, "position"), (8, "reference_velocities"), (9, "cross_track"),
                (10, "sync_errors"), (11, "formation")]]


def assert_png(path: Path) -> None:
    assert path.is_file(), path
    data = path.read_bytes()
    assert len(data) > 5000, f"{path}: suspiciously small ({len(data)} bytes)"
    assert data[:8] == PNG_SIGNATURE, f"{path}: not a PNG"
    assert not path.with_name(path.name + ".part").exists()


@pytest.fixture(scope="module")
def formation_record() -> RunRecord:
    sc = cfg.load(ROOT / "experiments" / "paper_formation.toml")
    return runner.simulate(sc, duration=4.0)


def test_plot_run_writes_the_figure_set(formation_record, tmp_path):
    paths = figures.plot_run(formation_record, tmp_path / "figs")
    assert [p.name for p in paths] == [f"{s}.png" for s in RUN_STEMS]
    for p in paths:
        assert_png(p)


def test_robot_selection_is_validated_before_writing(formation_record, tmp_path):
    with pytest.raises(ValueError, match="out of range"):
        figures.plot_run(formation_record, tmp_path / "bad", robots=[3])
    assert not (tmp_path / "bad").exists()


def test_short_failed_record_without_optional_signals_still_plots(formation_record, tmp_path):
    """A user controller that reports no gait/compensator signals, in a run that stopped after
    a few samples: every figure is still written (panels say what is missing), no crash."""
    k = 30
    dropped = {"lambda_dot", "lambda", "phi_o", "phi_ref", "phi_dot_ref", "phi_ddot_ref",
               "theta_ref", "vt_ref", "pt_ref", "u_lambda", "vbar_n"}
    signals = {n: v[:k] for n, v in formation_record.signals.items() if n not in dropped}
    nan = np.full_like(signals["theta"], np.nan)
    for derived in ("heading_err", "vt_err", "pt_err", "joint_err"):  # as derive() leaves them
        signals[derived] = nan
    rec = RunRecord(formation_record.scenario, "simplified", formation_record.t[:k], signals,
                    {"completed": False, "failure": "diverged at t = 0.3 s",
                     "controller": "user.mod:MyController"})
    assert np.isnan(rec.get("lambda_dot")).all()
    paths = figures.plot_run(rec, tmp_path, prefix="user_")
    assert [p.name for p in paths] == [f"user_{s}.png" for s in RUN_STEMS]
    for p in paths:
        assert_png(p)


CLAIMS = ("converge", "stability", "becomes zero", "move in the desired", "follows")


def test_default_titles_say_what_is_plotted_not_an_outcome(formation_record):
    """A run figure's title holds whatever the run did: no claim of convergence (a diverged run
    gets the same title); the paper's captions are quoted as the paper's, and a failed paper
    run says it failed."""
    from matplotlib import pyplot as plt

    for stem, fn in figures.RUN_FIGURES:
        fig = fn(formation_record)
        title = fig.get_suptitle()
        plt.close(fig)
        assert title and not any(c in title.lower() for c in CLAIMS), (stem, title)
    failed = RunRecord(formation_record.scenario, "simplified", formation_record.t,
                       formation_record.signals, {**formation_record.meta, "completed": False})
    text = "The cross-track errors of all snake robots converge to zero"
    assert paper.paper_title(9, text, formation_record) == f"Fig. 9, the paper's caption: “{text}”"
    assert paper.paper_title(9, text, failed).startswith("Fig. 9, this run failed")


def test_paper_figures_then_replot_without_simulating(tmp_path, monkeypatch, capsys):
    """paper_figures saves both records and plots from them; ``snake-mj figures --replot``
    re-plots the saved npz files and simulates nothing."""
    out = tmp_path / "figures"
    paths = paper.paper_figures(out, duration=2.0)
    assert [p.name for p in paths] == PAPER_FILES
    for p in paths:
        assert_png(p)
    single = RunRecord.load(out / "data" / "paper_single.npz")
    formation = RunRecord.load(out / "data" / "paper_formation.npz")
    assert single.t[-1] == pytest.approx(2.0) and single.n_robots == 1
    assert formation.t[-1] == pytest.approx(2.0) and formation.n_robots == 3

    def no_simulation(*args, **kwargs):
        raise AssertionError("re-plotting must not simulate")

    monkeypatch.setattr(runner, "simulate", no_simulation)
    # one figure from each record is enough to show both are re-read (and keeps this quick)
    monkeypatch.setattr(paper, "PAPER_FIGURES",
                        (paper.PAPER_FIGURES[0], paper.PAPER_FIGURES[-1]))
    for p in paths:
        p.unlink()
    stamps = {p: p.stat().st_mtime_ns for p in (out / "data").iterdir()}
    assert main(["figures", "--out", str(out), "--replot"]) == 0
    printed = capsys.readouterr().out.split()
    assert [Path(p).name for p in printed] == [PAPER_FILES[0], PAPER_FILES[-1]]
    for p in printed:
        assert_png(Path(p))
    assert {p: p.stat().st_mtime_ns for p in (out / "data").iterdir()} == stamps
    # --duration makes no sense with --replot
    assert main(["figures", "--out", str(out), "--replot", "--duration", "2"]) == 2


def test_replot_without_saved_records_is_bad_input(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "simulate", lambda *a, **k: pytest.fail("simulated"))
    with pytest.raises(cfg.ConfigError, match="no saved record"):
        paper.paper_figures(tmp_path / "f", resimulate=False, simulate_missing=False)
    assert not (tmp_path / "f").exists()
    assert main(["figures", "--out", str(tmp_path / "f"), "--replot"]) == 2
    assert not (tmp_path / "f").exists()
    (tmp_path / "g" / "data").mkdir(parents=True)
    for name in ("paper_single", "paper_formation"):
        (tmp_path / "g" / "data" / f"{name}.npz").write_bytes(b"not an npz")
    assert main(["figures", "--out", str(tmp_path / "g"), "--replot"]) == 2
    assert not list((tmp_path / "g").glob("*.png"))


def test_failed_paper_run_saves_plots_and_exits_1(tmp_path, monkeypatch, capsys):
    real_simulate = runner.simulate

    def failing(scenario, **kwargs):
        rec = real_simulate(scenario, duration=0.5)
        rec.meta.update(completed=False, failure="diverged at t = 0.5 s")
        raise runner.RunFailed("diverged at t = 0.5 s", rec)

    monkeypatch.setattr(runner, "simulate", failing)
    monkeypatch.setattr(paper, "PAPER_FIGURES", paper.PAPER_FIGURES[-1:])  # keep it quick
    with pytest.raises(paper.FiguresIncomplete) as info:
        paper.paper_figures(tmp_path / "a")
    assert set(info.value.failures) == {"paper_single", "paper_formation"}
    assert [p.name for p in info.value.paths] == ["fig11_formation.png"]
    assert RunRecord.load(tmp_path / "a" / "data" / "paper_single.npz").meta["completed"] is False
    assert main(["figures", "--out", str(tmp_path / "b")]) == 1
    assert Path(capsys.readouterr().out.split()[-1]).name == "fig11_formation.png"


def test_missing_experiments_dir_is_bad_input(tmp_path):
    assert main(["figures", "--out", str(tmp_path / "f"),
                 "--experiments", str(tmp_path / "nowhere")]) == 2
    assert not (tmp_path / "f").exists()


@pytest.mark.slow
def test_paper_figures_full_60s(tmp_path):
    """The real thing: the captions' claims hold in the 60 s runs the figures show."""
    out = tmp_path / "figures"
    paths = paper.paper_figures(out)
    assert [p.name for p in paths] == PAPER_FILES
    single = RunRecord.load(out / "data" / "paper_single.npz")
    form = RunRecord.load(out / "data" / "paper_formation.npz")
    t = single.t
    # Fig 3: joint errors decay (exponentially) from ~alpha to a small floor
    assert single["joint_err"][t > 10].max() < 1e-2 * single["joint_err"][0].max()
    # Fig 6: lambda_dot -> positive constant, |phi_o| <= alpha and -> 0
    lam = single["lambda_dot"][:, 0]
    assert lam[-1] > 0 and np.ptp(lam[t > 50]) < 0.05 * lam[-1]
    assert np.abs(single["phi_o"]).max() <= single.scenario.gait.amplitude
    assert abs(single["phi_o"][-1, 0]) < 1e-3
    # Fig 7: p_y -> 1
    assert abs(single["py"][-1, 0] - 1.0) < 0.02
    # Figs 8-10: v_t,ref -> v_d, cross-track and synchronisation errors -> 0
    assert np.allclose(form["vt_ref"][-1], form.scenario.formation.v_d, atol=1e-3)
    assert np.abs(form["cross_track"][-1]).max() < 0.02
    assert np.abs(form["sync_err"][-1]).max() < 5e-3


def test_many_robots_keep_legends_and_notes_inside_the_figure(tmp_path):
    """50 robots: capped legends and a range instead of 50 final values (no layout collapse)."""
    import warnings

    from snake_mj.core import config
    from snake_mj.presentation.figures import plot_run
    from snake_mj.presentation.figures.style import MAX_LEGEND
    from snake_mj.simulation.runner import simulate

    robots = [{"id": i + 1, "y_path": 0.5 * i, "y0": 0.5 * i} for i in range(50)]
    rec = simulate(config.Scenario().replace(**{"formation.robots": robots,
                                               "simulation.duration": 1.0}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # "constrained_layout not applied" would raise
        paths = plot_run(rec, tmp_path)
    assert len(paths) == 9 and all(p.stat().st_size > 0 for p in paths)
    assert MAX_LEGEND < 50
