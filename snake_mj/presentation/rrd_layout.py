"""The default layout (blueprint) stored in ``run.rrd``: which plots, of which series, where.

Each overview plot is a :class:`Panel`: signals of one unit, each written as its own entity per
robot (:data:`PLOTTED`, so a plot's legend lists exactly what it draws), the legend in a corner
off the start-up transient. ``snake_mj.presentation.rrd`` writes the recording; docs/rerun.md
describes the layout.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from snake_mj.simulation.record import SIGNALS, RunRecord

TIMELINE = "sim_time"
"""The recording's one timeline: the sample time t [s] (a duration, ns)."""


@dataclass(frozen=True)
class Panel:
    """One time-series plot of the default layout: the signals ``signals`` of every robot.

    Every signal of a panel has the same unit (``SIGNALS``), which the title ends with; each is
    its own entity per robot (``rrd.signal_path``), so the plot holds exactly these series
    and its legend names them, ``r{id} {signal}``. ``corner``: where the legend sits, a
    corner the curves leave empty once the start-up transient is over (right, the end of
    the run: the top for an error that decays to zero, the bottom for a quantity that rises
    from zero to its steady value).
    """

    label: str                # what is plotted, without the unit (short: a narrow plot cuts it)
    signals: tuple[str, ...]  # the record's signal names, in legend order
    corner: str = "RightTop"  # a rerun Corner2D name

    @property
    def unit(self) -> str:
        (unit,) = {SIGNALS[s][0] for s in self.signals}
        return unit

    @property
    def title(self) -> str:
        return f"{self.label} [{self.unit}]"


OVERVIEW_COLUMNS: tuple[tuple[Panel, ...], ...] = (
    (Panel("cross-track error p̄_y − y_j", ("cross_track",)),
     Panel("heading error θ − θ_ref", ("heading_err",)),
     Panel("position error p_t − p_t,ref", ("pt_err",)),
     Panel("synchronisation error (51)", ("sync_err",))),
    (Panel("velocity v_t, reference v_t,ref", ("vt", "vt_ref"), "RightBottom"),
     Panel("gait frequency λ̇", ("lambda_dot",), "RightBottom"),
     Panel("joint offset φ_o", ("phi_o",))),
)
"""The default layout's overview plots beside the plane view, column by column."""
JOINT_PANEL = Panel("joint coordinates φ, references φ_ref", ("phi", "phi_ref"))
"""The plot of each robot in the tab "joints" (series i-1 = joint i)."""
PLOTTED = tuple(s for column in OVERVIEW_COLUMNS for panel in column for s in panel.signals)
"""The (T, R) signals of the overview panels: each is its own entity per robot."""
LEGEND_MAX_SERIES = 9
"""A plot with more series than this shows no legend (it would cover the curves); the
colours say which robot (``palette.robot_rgb``) and a hover names the series."""


def _plot(rrb, title: str, wanted: tuple[str, ...], entities: Sequence, *,
          corner: str = "RightTop"):
    """A time-series view of the entities holding only ``wanted`` signals (so its legend lists
    exactly the series it plots); None when there are none. The legend sits in ``corner``
    (a ``Corner2D`` name) and is hidden above :data:`LEGEND_MAX_SERIES` series."""
    mine = [e for e in entities if set(e.signals) <= set(wanted)]
    if not mine:
        return None
    n_series = sum(len(e.signals) for e in mine)
    legend = rrb.PlotLegend(corner=getattr(rrb.Corner2D, corner),
                            visible=n_series <= LEGEND_MAX_SERIES)
    return rrb.TimeSeriesView(name=title, origin="/robots", contents=[f"+ /{e.path}" for e in mine],
                              plot_legend=legend)


def blueprint(rrb, record: RunRecord, entities: Sequence, *, with_scene: bool):
    """The stored layout of ``record``'s recording (``rrb``: ``rerun.blueprint``): tab
    "overview" (the plane view of ``world/`` if ``with_scene``, the panels of
    :data:`OVERVIEW_COLUMNS`), tab "joints" (:data:`JOINT_PANEL` per robot), tab "provenance".
    ``entities``: the scalar entities written (``path``, ``signals``, ``robot_id``,
    ``per_joint``); a panel without any is left out."""
    columns = []
    for column in OVERVIEW_COLUMNS:
        plots = [v for panel in column
                 if (v := _plot(rrb, panel.title, panel.signals, entities, corner=panel.corner))]
        if plots:
            columns.append(rrb.Vertical(*plots))
    left = []
    if with_scene:
        y = np.array([rb.y_path for rb in record.scenario.formation.robots])
        px0 = np.asarray(record["px"])[0]
        x0 = float(px0[np.isfinite(px0)].mean()) if np.isfinite(px0).any() else 0.0
        y0 = float(y.mean())
        spread = float(y.max() - y.min()) + 2.0
        eye = rrb.EyeControls3D(position=(x0, y0 - 0.8 * spread, 1.2 * spread), look_target=(x0, y0, 0.0),
                                eye_up=(0.0, 0.0, 1.0), tracking_entity="/world/formation/frp")
        left.append(rrb.Spatial3DView(name="plane", origin="/world", eye_controls=eye))
    overview = left + columns
    shares = [4] * len(left) + [3] * len(columns)
    tabs = []
    if overview:
        tabs.append(rrb.Horizontal(*overview, name="overview", column_shares=shares))
    joint_views = []
    for rb in record.scenario.formation.robots:
        mine = [e for e in entities if e.robot_id == rb.id and e.per_joint]
        view = _plot(rrb, f"robot {rb.id}: {JOINT_PANEL.title}", JOINT_PANEL.signals, mine,
                     corner=JOINT_PANEL.corner)
        if view is not None:
            joint_views.append(view)
    if joint_views:
        tabs.append(rrb.Vertical(*joint_views, name="joints"))
    tabs.append(rrb.Vertical(rrb.TextDocumentView(name="run", origin="/provenance/run"),
                             rrb.TextDocumentView(name="scenario", origin="/provenance/scenario"),
                             name="provenance"))
    # the side panels start collapsed (one click opens them): the plots get the width
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=0), rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         auto_layout=False, auto_views=False)
