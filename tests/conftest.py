"""Shared fixtures for the issue-2 suite: the paper's scenarios and the closed-loop runs that
several test modules read.

Every 60 s run is simulated once per session and shared; tests read the recorded signals
(``RunRecord.signals``, (T, R[, N-1]) arrays) and check them against the paper's claims.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from snake_mj.presentation.video import select_gl_backend

select_gl_backend()  # before anything imports mujoco (tests render offscreen)

from snake_mj.core import config  # noqa: E402
from snake_mj.simulation.runner import simulate  # noqa: E402

pytest.register_assert_rewrite("helpers")   # its shared assertions report like a test's own

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"


def window(record, t0: float, t1: float | None = None) -> np.ndarray:
    """Boolean mask of the samples with t0 <= t <= t1 (t1 defaults to the end)."""
    t = record.t
    t1 = t[-1] if t1 is None else t1
    return (t >= t0 - 1e-9) & (t <= t1 + 1e-9)


def window_max(record, name: str, spans, robot: int = 0) -> list[float]:
    """max |signal| of one robot over each (t0, t1) span."""
    x = np.abs(record[name][:, robot])
    return [float(x[window(record, a, b)].max()) for a, b in spans]


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> dict[str, float]:
    """Compile the kernels (or load them from numba's cache) once, before the first test, so
    that ``--durations`` times the tests and not the compiler: what ``snake-mj warmup`` runs
    (snake_mj.simulation.warmup.WARMUPS: a few periods of each plant's configurations).
    Returns :func:`snake_mj.core.compiled.compile_times`; nothing to do without numba
    (SNAKE_MJ_NO_JIT=1). Under xdist the plants are shared out between the workers: worker i
    warms plant i mod 2 first, then the others (by then, on a fresh cache, mostly compiled by
    another worker and loaded from the cache), so each worker has every kernel before its first
    test and the workers compile less of it twice."""
    import os

    from snake_mj.core import compiled
    from snake_mj.plants import PLANTS
    from snake_mj.simulation.warmup import warm_up
    if not compiled.enabled():
        return {}
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    first = PLANTS if workers < 2 or not worker.isdigit() else (PLANTS[int(worker) % len(PLANTS)],)
    warm_up(plants=first)
    rest = tuple(p for p in PLANTS if p not in first)
    if rest:
        warm_up(plants=rest)
    return compiled.compile_times()


HEAVY_FIRST = (
    "test_sweep_engine.py", "test_faults_effects.py", "test_command_signals.py", "test_envelope.py",
    "test_faults.py", "test_readme_numbers.py", "test_output_paths.py", "test_safe_output.py",
    "test_library_api.py", "test_calibrate.py", "test_figures.py", "test_sweep_report.py",
    "test_law_recipe.py", "test_video.py", "test_regression.py", "test_envs.py",
    "test_sweep_calibrated.py", "test_calibration.py", "test_sweep_processes.py", "test_outcome.py",
    "test_video_captions.py")
"""Test files by their measured time, heaviest first (``--durations=0`` of the whole suite on 2
workers, 2026-12-22, each file over 9 s). Under xdist's ``--dist loadfile`` the files are handed
out in collection order (pyproject's ``--no-loadscope-reorder``), so the longest start first and
the run does not end waiting on one long file: only the order changes, never what runs."""


def pytest_collection_modifyitems(config, items):
    """Collect the files of :data:`HEAVY_FIRST` first, in its order; the rest after them in
    their own order (within a file the order is untouched)."""
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    order = {id(item): n for n, item in enumerate(items)}
    items.sort(key=lambda item: (rank.get(item.path.name, len(rank)), order[id(item)]))


def pytest_terminal_summary(terminalreporter):
    """Say how long the kernels took to compile (or load) before the tests, outside every
    test's duration."""
    from snake_mj.core import compiled
    times = compiled.compile_times()
    if times:
        terminalreporter.write_line(f"kernels compiled or loaded from numba's cache before the tests: "
                                    f"{sum(times.values()):.1f} s ({len(times)} warm-ups)")


@pytest.fixture(scope="session")
def experiments_dir() -> Path:
    return EXPERIMENTS


@pytest.fixture(scope="session")
def paper_single() -> config.Scenario:
    """experiments/paper_single.toml: one robot, path y = 1, start at the origin (Figs 3-7)."""
    return config.load(EXPERIMENTS / "paper_single.toml")


@pytest.fixture(scope="session")
def paper_formation() -> config.Scenario:
    """experiments/paper_formation.toml: the triangle of Figs 8-11."""
    return config.load(EXPERIMENTS / "paper_formation.toml")


@pytest.fixture(scope="session")
def single_run(paper_single):
    """60 s of the paper's single-robot scenario on the simplified plant (default settings)."""
    return simulate(paper_single, plant="simplified")


@pytest.fixture(scope="session")
def single_run_model(paper_single):
    """The single-robot run with θ̇_ref, θ̈_ref differentiated through the model: θ_ref is the
    LOS heading itself, as the paper's analysis assumes."""
    sc = paper_single.replace(**{"guidance.reference_derivatives": "model"})
    return simulate(sc, plant="simplified")


@pytest.fixture(scope="session")
def formation_run(paper_formation):
    """60 s of the paper's triangle on the simplified plant."""
    return simulate(paper_formation, plant="simplified")


@pytest.fixture(scope="session")
def fine_single_run(paper_single):
    """20 s of the single-robot scenario with the approximations of the implementation made
    small, so the paper's closed-loop identities can be checked tightly:

    - dt = 2 ms (the reference's Taylor extension and the zero-order hold are then accurate),
    - φ_o reference filter (19) at ω_n = 60 rad/s (φ_o ≈ the static compensator (17)),
    - δ̇2 dirty-derivative time constant 10 ms (δ̇2 in (35) ≈ the true derivative).
    """
    sc = paper_single.replace(**{"simulation.dt": 0.002, "filter.omega_n": 60.0,
                                 "filter.delta2_tau": 0.01, "simulation.duration": 20.0})
    return simulate(sc, plant="simplified")


@pytest.fixture(scope="session")
def offpath_run():
    """60 s of one robot started 0.5 m off its path y = 0 and headed 30° away from it."""
    return simulate(_offpath_scenario(), plant="simplified")


@pytest.fixture(scope="session")
def offpath_run_model():
    """The off-path run with θ̇_ref, θ̈_ref differentiated through the model ("model")."""
    sc = _offpath_scenario().replace(**{"guidance.reference_derivatives": "model"})
    return simulate(sc, plant="simplified")


def _offpath_scenario():
    return config.Scenario().replace(**{
        "name": "offpath",
        "formation.robots": [{"id": 1, "y_path": 0.0, "y0": 0.5, "theta0_deg": 30.0}],
    })


@pytest.fixture(scope="session")
def gl_ready():
    """An offscreen OpenGL context can be made; skip (no EGL/OSMesa) with the renderer's message."""
    import mujoco

    from snake_mj.presentation import video
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    try:
        video.FrameRenderer(model, 32, 32).close()
    except RuntimeError as exc:
        pytest.skip(f"no offscreen OpenGL: {exc}")

