"""The public API: ``snake_mj.run`` writes what the CLI writes, figures in every format, and
the library changes nothing global (matplotlib backend and style) and logs instead of printing.
"""

from __future__ import annotations

import json
import logging
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

import snake_mj
from snake_mj import cli
from snake_mj.plants.base import PlantDiverged
from snake_mj.plants.simplified import SimplifiedPlant
from snake_mj.presentation.figures import overlay_files, plot_overlays, plot_run, run_figure_files
from snake_mj.studies.run import OutputOptions

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "experiments" / "paper_formation.toml"
SIGNATURES = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-", "svg": b"<?xml"}


@pytest.fixture(scope="module")
def short_record():
    return snake_mj.simulate(snake_mj.load(CONFIG), duration=1.0)


def test_public_names_and_version():
    assert snake_mj.__version__ == metadata.version("snake_mj")
    for name in snake_mj.__all__:
        assert getattr(snake_mj, name) is not None, name
    with pytest.raises(AttributeError):
        snake_mj.no_such_name  # noqa: B018


def test_run_writes_what_the_cli_writes(tmp_path):
    opts = OutputOptions(video=False, rrd=False, figure_format="svg")
    sc = snake_mj.load(CONFIG).replace(**{"simulation.duration": 2.0})
    result = snake_mj.run(sc, out=tmp_path / "lib", outputs=opts)
    assert result.ok and result.completed and result.errors == []
    assert cli.main(["run", str(CONFIG), "--duration", "2", "--out", str(tmp_path / "cli"),
                     "--quiet", "--no-video",
                     "--no-rrd", "--figure-format", "svg"]) == 0
    lib = sorted(p.relative_to(tmp_path / "lib").as_posix() for p in result.files)
    made = json.loads((tmp_path / "cli" / "manifest.json").read_text())["files"]
    assert lib == sorted(made)
    assert {f"figures/{n}" for n in run_figure_files("svg")} <= set(lib)
    for name in lib:  # the same run, the same numbers (only the wall time differs)
        if name == "timeseries.npz":
            a = snake_mj.RunRecord.load(tmp_path / "lib" / name)
            b = snake_mj.RunRecord.load(tmp_path / "cli" / name)
            assert a.signals.keys() == b.signals.keys()
            assert all(np.array_equal(a[k], b[k]) for k in a.signals)
    ma, mb = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("lib", "cli"))
    ma.pop("wall_s"), mb.pop("wall_s"), ma.pop("realtime_factor"), mb.pop("realtime_factor")
    assert ma == mb
    svg = (tmp_path / "lib" / "figures" / "heading.svg").read_bytes()
    assert svg.startswith(SIGNATURES["svg"]) and b"<svg" in svg[:400]


@pytest.mark.parametrize("fmt", ["png", "pdf", "svg"])
def test_figures_in_every_format(short_record, tmp_path, fmt):
    paths = plot_run(short_record, tmp_path, fmt=fmt)
    assert [p.name for p in paths] == run_figure_files(fmt)
    for p in paths:
        assert p.read_bytes().startswith(SIGNATURES[fmt]), p
    assert not list(tmp_path.glob("*.part"))


def test_a_figure_format_outside_the_choices_is_refused(tmp_path, capsys):
    with pytest.raises(snake_mj.ConfigError, match="figure_format = 'jpg': one of png, pdf, svg"):
        OutputOptions(figure_format="jpg")
    assert cli.main(["run", str(CONFIG), "--out", str(tmp_path / "o"), "--figure-format", "jpg"]) == 2
    assert "--figure-format" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("field, value, needle", [
    ("camera", "side", "camera = 'side': one of track, top"),
    ("fps", 0.0, "fps = 0.0: allowed range is (0, 240]"),
    ("size", (8, 480), "size = (8, 480): (width, height), each in [16, 4096]"),
])
def test_output_options_name_the_field_and_range(field, value, needle):
    with pytest.raises(snake_mj.ConfigError) as info:
        OutputOptions(**{field: value})
    assert needle in str(info.value)


def test_drawing_changes_no_global_matplotlib_state(short_record, tmp_path):
    import matplotlib
    backend, params = matplotlib.get_backend(), dict(matplotlib.rcParams)
    paths = plot_overlays(short_record, short_record, tmp_path, fmt="pdf")
    plot_run(short_record, tmp_path / "run")
    assert [p.name for p in paths] == overlay_files("pdf")
    assert matplotlib.get_backend() == backend
    assert dict(matplotlib.rcParams) == params


def test_a_failed_run_is_returned_written_and_logged(tmp_path, monkeypatch, caplog):
    original = SimplifiedPlant.step

    def step(self, command, dt):
        if self.time >= 0.5:
            raise PlantDiverged(self.time, "test signal", "forced")
        return original(self, command, dt)

    monkeypatch.setattr(SimplifiedPlant, "step", step)
    with caplog.at_level(logging.WARNING, logger="snake_mj"):
        result = snake_mj.run(CONFIG, out=tmp_path / "o",
                              outputs=OutputOptions(video=False, rrd=False, figures=False))
    assert not result.completed and not result.ok
    assert result.metrics["completed"] is False and "test signal" in result.metrics["failure"]
    assert any("run failed" in r.getMessage() and "test signal" in r.getMessage()
               for r in caplog.records)
    assert (tmp_path / "o" / "metrics.json").is_file()
