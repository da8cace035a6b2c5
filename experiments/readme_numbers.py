"""The physics numbers README and docs/ quote, produced by the runs they describe.

Every physics number the documents state (README.md and docs/*.md: ``documents()``; most live in
docs/transfer.md) is a *fact* here: a named value computed from one or more deterministic runs,
with the text the documents print for it. The file that is a number's home marks it as

    <!--n:KEY-->TEXT<!--/n-->

(an HTML comment pair that GitHub does not render), and ``docs/readme_numbers.json`` holds
every fact's value, text and meaning. Benchmark timings are not facts: they vary by machine
and are labelled in docs/benchmarks.md with the machine and date they were taken on.

    python experiments/readme_numbers.py            # run everything, write docs/readme_numbers.json
    python experiments/readme_numbers.py --readme   # ... and rewrite every document's marked numbers
    python experiments/readme_numbers.py --check    # the documents' marks against the JSON (no runs)
    python experiments/readme_numbers.py --groups transfer,servo   # a subset (no writing)

tests/test_readme_numbers.py checks the documents' marks against the JSON (fast) and re-runs the
cheap groups, failing when the tree no longer produces the committed text (slow).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace as dc_replace
from pathlib import Path

import numpy as np

from snake_mj.core import config as cfg
from snake_mj.control.paper import OpenLoopGait, PaperController
from snake_mj.analysis.metrics import compute_metrics, last_window
from snake_mj.core.simplified_model import SimplifiedModel
from snake_mj.simulation.record import RunRecord
from snake_mj.simulation.runner import RunFailed, simulate

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
RESULTS = ROOT / "docs" / "readme_numbers.json"
EXPERIMENTS = ROOT / "experiments"
MARK = re.compile(r"<!--n:([\w.\-]+)-->(.*?)<!--/n-->", re.S)

# ------------------------------------------------------------------------------------------
# Runs: each a scenario, a plant and optionally a controller; simulated once per process.
# ------------------------------------------------------------------------------------------


class NoJerk:
    """The paper's controller with the reference's third derivative dropped: the plant then
    holds φ̈_ref over the control period (what the Taylor-3 command of JointCommand avoids)."""

    def __init__(self, scenario):
        self.inner = PaperController(scenario)

    def reset(self, state):
        self.inner.reset(state)

    def step(self, t, state):
        out = self.inner.step(t, state)
        cmd = dc_replace(out.command, phi_dddot_ref=np.zeros_like(out.command.phi_dddot_ref))
        return dc_replace(out, command=cmd)


@dataclass(frozen=True)
class Run:
    scenario: str                     # file in experiments/
    plant: str
    changes: tuple = ()               # dotted-key overrides, as Scenario.replace takes them
    controller: Callable | None = None  # factory(scenario) -> controller; None: the scenario's


TRI, SINGLE = "paper_formation.toml", "paper_single.toml"
MODEL = (("guidance.reference_derivatives", "model"),)
TURN_PHI_O = 0.005
"""Constant joint offset φ_o [m] of the open-loop turning runs (11 % of the gait amplitude)."""
TURN_DURATION = 20.0
"""Duration of the open-loop turning runs [s]; v_θ is averaged over the second half."""

RUNS: dict[str, Run] = {
    "tri_sim": Run(TRI, "simplified"),
    "tri_mj": Run(TRI, "mujoco"),
    "tri_sim_model": Run(TRI, "simplified", MODEL),
    "tri_mj_model": Run(TRI, "mujoco", MODEL),
    "tri_mj_model_300s": Run(TRI, "mujoco", MODEL + (("simulation.duration", 300.0),)),
    "tri_sim_nojerk": Run(TRI, "simplified", controller=NoJerk),
    "tri_servo": Run(TRI, "mujoco", (("mujoco.actuation", "servo"),)),
    "tri_coulomb": Run(TRI, "mujoco", (("mujoco.friction", "coulomb"),)),
    "tri_mj_halfstep": Run(TRI, "mujoco", (("mujoco.timestep", 0.0005),)),
    "tri_mj_2ms": Run(TRI, "mujoco", (("mujoco.timestep", 0.002),)),
    **{f"tri_n{n}_mu": Run(TRI, "mujoco", (("robot.n_links", n),)) for n in (6, 7, 8, 12)},
    **{f"tri_n{n}_si": Run(TRI, "simplified", (("robot.n_links", n),)) for n in (6, 7)},
    "single_n8_mj": Run(EXPERIMENTS / "regression" / "mujoco_n8_single.toml", "mujoco",
                        (("simulation.duration", 60.0),)),
}


def scenario_of(run: Run) -> cfg.Scenario:
    path = run.scenario if isinstance(run.scenario, Path) else EXPERIMENTS / run.scenario
    data = cfg.read_toml(path, "scenario")
    data.pop("regression", None)
    data.setdefault("name", path.stem)
    return cfg.from_dict(data).replace(**dict(run.changes))


_cache: dict[str, RunRecord] = {}


def record(name: str) -> RunRecord:
    """The record of run ``name`` (a failed run's record is what ran until it stopped)."""
    if name not in _cache:
        run = RUNS[name]
        sc = scenario_of(run)
        controller = run.controller(sc) if run.controller else None
        t0 = time.perf_counter()
        try:
            rec = simulate(sc, plant=run.plant, controller=controller)
        except RunFailed as exc:
            rec = exc.record
        print(f"  run {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        _cache[name] = rec
    return _cache[name]


def turning(plant: str, omega: float) -> float:
    """Open-loop turning gain: mean v_θ over the second half of a run at gait frequency
    ``omega`` [rad/s] with constant φ_o = TURN_PHI_O, divided by φ_o [rad/s per m]."""
    key = f"turn_{plant}_{omega:.6g}"
    if key not in _cache:
        sc = cfg.load(EXPERIMENTS / SINGLE).replace(**{"simulation.duration": TURN_DURATION})
        rec = simulate(sc, plant=plant, controller=OpenLoopGait(sc, omega=omega, phi_o=TURN_PHI_O))
        _cache[key] = rec
    rec = _cache[key]
    half = rec.t >= rec.t[-1] / 2
    return float(np.mean(rec["v_theta"][half, 0]) / TURN_PHI_O)


# ------------------------------------------------------------------------------------------
# Statistics of a record (last-window ones use the metrics' window).
# ------------------------------------------------------------------------------------------


def window(rec: RunRecord) -> np.ndarray:
    return last_window(rec.t)


def last_mean(rec: RunRecord, name: str) -> np.ndarray:
    """(R,) mean of a signal over the last WINDOW_S."""
    return np.mean(rec.get(name)[window(rec)], axis=0)


def sway(rec: RunRecord, name: str) -> np.ndarray:
    """(R,) half the peak-to-peak range of a signal over the last WINDOW_S (its ± amplitude)."""
    x = rec.get(name)[window(rec)]
    return 0.5 * (x.max(axis=0) - x.min(axis=0))


def rms_last(rec: RunRecord, name: str) -> np.ndarray:
    return np.sqrt(np.mean(rec.get(name)[window(rec)] ** 2, axis=0))


def robot_metrics(rec: RunRecord) -> list[dict]:
    return compute_metrics(rec)["robots"]


def failure_time(rec: RunRecord) -> float | None:
    """When a failed run stopped [s], from its failure message (None when it completed)."""
    if rec.meta.get("completed", True):
        return None
    m = re.search(r"t = ([\d.]+) s", rec.meta.get("failure") or "")
    return float(m.group(1)) if m else float(rec.t[-1])


def outcome(rec: RunRecord) -> str:
    """'runs to the end' or 'diverges at X s, robot r'."""
    if rec.meta.get("completed", True):
        return "runs to the end"
    m = re.search(r"robot (\d+)", rec.meta.get("failure") or "")
    who = f", robot {m.group(1)}" if m else ""
    return f"diverges at {failure_time(rec):.3f} s{who}"


def first_second_max(rec: RunRecord, name: str) -> float:
    """max over robots and the first simulated second of |signal|."""
    return float(np.max(np.abs(rec.get(name)[rec.t <= 1.0 + 1e-9])))


# ------------------------------------------------------------------------------------------
# Facts, in groups that share runs. Each group returns {key: (value, text)}.
# ------------------------------------------------------------------------------------------

Facts = dict[str, tuple[object, str]]


def _range(values, fmt: str, unit: str = "") -> str:
    """'a' when a and b print the same, else 'a–b'."""
    lo, hi = format(min(values), fmt), format(max(values), fmt)
    return (lo if lo == hi else f"{lo}–{hi}") + unit


def _signed(x: float, fmt: str) -> str:
    s = format(x, "+" + fmt)
    if float(s) == 0.0:
        s = format(0.0, fmt)  # no "-0.000" or "+0.000"
    return s.replace("-", "−")


def transfer_table(sim: RunRecord, mj: RunRecord) -> str:
    a, b = robot_metrics(sim), robot_metrics(mj)
    lines = ["| robot | final sync_err [m] | final cross-track [m] | "
             "mean cross-track, last 10 s [m] | mean v_t, last 10 s [m/s] |",
             "|---|---:|---:|---:|---:|"]
    for i, (ra, rb) in enumerate(zip(a, b)):
        label = f"{ra['id']} (simplified / MuJoCo)" if i == 0 else f"{ra['id']}"
        cells = [f"{_signed(ra['final']['sync_err'], '.4f')} / {_signed(rb['final']['sync_err'], '.4f')}",
                 f"{_signed(ra['final']['cross_track'], '.3f')} / {_signed(rb['final']['cross_track'], '.3f')}",
                 f"{_signed(ra['mean_last_10s']['cross_track'], '.3f')} / "
                 f"{_signed(rb['mean_last_10s']['cross_track'], '.3f')}",
                 f"{ra['mean_last_10s']['vt']:.4f} / {rb['mean_last_10s']['vt']:.4f}"]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n" + "\n".join(lines) + "\n"


def g_transfer() -> Facts:
    sim, mj = record("tri_sim"), record("tri_mj")
    msim = robot_metrics(sim)
    ld_sim, ld_mj = last_mean(sim, "lambda_dot"), last_mean(mj, "lambda_dot")
    ct_diff = np.abs(last_mean(sim, "cross_track") - last_mean(mj, "cross_track"))
    sc = sim.scenario
    eps = SimplifiedModel.from_config(sc.robot).eps
    je_sim, je_mj = rms_last(sim, "joint_err"), rms_last(mj, "joint_err")
    final_ct_sim = max(abs(r["final"]["cross_track"]) for r in msim)
    f: Facts = {
        "transfer.table": (None, transfer_table(sim, mj)),
        "transfer.sway.theta": (float(sway(mj, "theta").max()), f"{sway(mj, 'theta').max():.2f}"),
        "transfer.sway.v_theta": (float(sway(mj, "v_theta").max()), f"{sway(mj, 'v_theta').max():.1f}"),
        "transfer.sway.vn": (float(sway(mj, "vn").max()), f"{sway(mj, 'vn').max():.2f}"),
        "transfer.sway.cross_track": (sway(mj, "cross_track").tolist(),
                                      _range(sway(mj, "cross_track"), ".2f")),
        "transfer.eps": (eps, f"{eps:.2f}".replace("-", "−")),
        "transfer.mean_ct_agree_mm": (float(ct_diff.max()), f"{1e3 * ct_diff.max():.1f}"),
        "transfer.lambda_dot.mujoco": (ld_mj.tolist(), _range(ld_mj, ".1f")),
        "transfer.lambda_dot.simplified": (ld_sim.tolist(), _range(ld_sim, ".1f")),
        "transfer.lambda_dot_peak.mujoco": (float(np.max(np.abs(mj["lambda_dot"]))),
                                            f"{np.max(np.abs(mj['lambda_dot'])):.0f}"),
        "transfer.lambda_dot.mujoco_final_range": (
            [float(mj["lambda_dot"][window(mj)].min()), float(mj["lambda_dot"][window(mj)].max())],
            f"{mj['lambda_dot'][window(mj)].min():.1f}–{mj['lambda_dot'][window(mj)].max():.1f}"),
        "transfer.final_ct_sim_filter": (final_ct_sim, f"{final_ct_sim:.3f}"),
        "joint_err.simplified_mm": (float(je_sim.max()), f"{1e3 * je_sim.max():.2f}"),
        "joint_err.mujoco_mm": (float(je_mj.max()), f"{1e3 * je_mj.max():.2f}"),
        "delta1.simplified": (float(last_mean(sim, "delta1").mean()),
                              f"{last_mean(sim, 'delta1').mean():.3f}"),
    }
    return f


def g_model_derivatives() -> Facts:
    """Why "model" derivatives leave robots 1 and 3 off their paths on MuJoCo.

    With "model", θ̈_ref = -Δë/q + 2Δeė²/q² (q = Δ² + e², guidance.los_heading) takes the
    measured ė = d p̄_y/dt but the model's ë, which has no gait-rate part. p̄_y = p_y + ε sin θ
    carries the heading sway, so ė sways too and ⟨ė²⟩ > 0: the 2Δeė²/q² term has a mean
    ≈ 2e⟨ė²⟩/Δ³ that the true ë would cancel (⟨δe·ë⟩ = -⟨ė²⟩) and the model's does not. (17)
    balances it with a heading error: θ - θ_ref ≈ -θ_ref · 2⟨ė²⟩/(k_θ Δ²).
    """
    sim, mj, long = record("tri_sim_model"), record("tri_mj_model"), record("tri_mj_model_300s")
    mj_f = record("tri_mj")
    outer = [0, 2]
    off = np.abs(last_mean(mj, "cross_track"))[outer]
    off_long = np.abs(last_mean(long, "cross_track"))[outer]
    tau = (long.t[-1] - mj.t[-1]) / np.log(off / off_long)       # e ∝ exp(-t/τ) between them
    w = window(mj)
    ratio = (np.mean(mj["theta"][w], axis=0) / np.mean(mj["theta_ref"][w], axis=0))[outer]
    e_dot = mj["vt"] * np.sin(mj["theta"]) + mj["vbar_n"] * np.cos(mj["theta"])
    e_dot2 = np.mean(e_dot[w] ** 2, axis=0)[outer]
    sc = mj.scenario
    gain = 2.0 * e_dot2 / (sc.gains.k_theta * sc.guidance.look_ahead ** 2)
    eps = abs(SimplifiedModel.from_config(sc.robot).eps)
    sway_part = eps * np.sqrt(np.mean(mj["v_theta"][w] ** 2, axis=0))[outer]
    final_ct = max(abs(r["final"]["cross_track"]) for r in robot_metrics(sim))
    return {
        "model.offset_60s": (off.tolist(), _range(off, ".2f")),
        "model.offset_300s": (off_long.tolist(), _range(off_long, ".2f")),
        "model.tau": (tau.tolist(), _range(tau, ".0f")),
        "model.tau_los": (sc.guidance.look_ahead / sc.formation.v_d,
                          f"{sc.guidance.look_ahead / sc.formation.v_d:.0f}"),
        "model.heading_fraction_pct": (ratio.tolist(), _range(100 * ratio, ".0f")),
        "model.edot_rms": (np.sqrt(e_dot2).tolist(), _range(np.sqrt(e_dot2), ".2f")),
        "model.eps_vtheta_rms": (sway_part.tolist(), _range(sway_part, ".2f")),
        "model.edot2_gain": (gain.tolist(), _range(gain, ".2f")),
        "model.phi_o_cmd_sway": (float(sway(mj, "phi_o_cmd").max()), f"{sway(mj, 'phi_o_cmd').max():.3f}"),
        "filter.phi_o_cmd_sway": (float(sway(mj_f, "phi_o_cmd").max()),
                                  f"{sway(mj_f, 'phi_o_cmd').max():.3f}"),
        "model.final_ct_sim": (final_ct, f"{final_ct:.3f}"),
    }


def g_jerk() -> Facts:
    rec = record("tri_sim_nojerk")
    je = float(rms_last(rec, "joint_err").max())
    alpha = rec.scenario.gait.amplitude
    return {"joint_err.nojerk_mm": (je, f"{1e3 * je:.2f}"),
            "joint_err.nojerk_pct_alpha": (je / alpha, f"{100 * je / alpha:.1f}")}


def g_turning() -> Facts:
    ld_sim = float(last_mean(record("tri_sim"), "lambda_dot").mean())
    ld_mj = float(last_mean(record("tri_mj"), "lambda_dot").mean())
    w = round(ld_sim, 1)
    same = turning("mujoco", w) / turning("simplified", w)
    own = turning("mujoco", round(ld_mj, 1)) / turning("simplified", w)
    return {"turning.omega": (w, f"{w:.1f}"),
            "turning.same_omega": (same, f"{same:.1f}"),
            "turning.omega_mj": (round(ld_mj, 1), f"{ld_mj:.1f}"),
            "turning.own_omega": (own, f"{own:.1f}")}


def g_servo() -> Facts:
    rec = record("tri_servo")
    m = robot_metrics(rec)
    sync = max(abs(r["final"]["sync_err"]) for r in m)
    ct = max(abs(r["mean_last_10s"]["cross_track"]) for r in m)
    vt = [r["mean_last_10s"]["vt"] for r in m]
    return {"servo.outcome": (rec.meta.get("completed", True), outcome(rec)),
            "servo.final_sync": (sync, f"{sync:.4f}"),
            "servo.mean_ct": (ct, f"{ct:.3f}"),
            "servo.mean_vt": (vt, _range(vt, ".3f"))}


def g_coulomb() -> Facts:
    rec = record("tri_coulomb")
    m = robot_metrics(rec)
    sync = max(abs(r["final"]["sync_err"]) for r in m)
    vt = [r["mean_last_10s"]["vt"] for r in m]
    he = [r["rms_last_10s"]["heading_err"] for r in m]
    ct = max(abs(r["final"]["cross_track"]) for r in m)
    mct = max(abs(r["mean_last_10s"]["cross_track"]) for r in m)
    return {"coulomb.outcome": (rec.meta.get("completed", True), outcome(rec)),
            "coulomb.final_sync": (sync, f"{sync:.4f}"),
            "coulomb.mean_vt": (vt, _range(vt, ".3f")),
            "coulomb.rms_heading": (he, _range(he, ".2f")),
            "coulomb.final_ct": (ct, f"{ct:.2f}"),
            "coulomb.mean_ct": (mct, f"{mct:.3f}")}


def g_other_n() -> Facts:
    f: Facts = {}
    for n in (6, 7, 8, 12):
        mj = record(f"tri_n{n}_mu")
        f[f"n{n}.triangle.mujoco"] = (failure_time(mj), outcome(mj))
    sims = [record(f"tri_n{n}_si") for n in (6, 7)]
    f["n6_7.triangle.simplified"] = (
        [failure_time(r) for r in sims],
        "both run to the end" if all(r.meta.get("completed", True) for r in sims)
        else "; ".join(f"N = {n}: {outcome(r)}" for n, r in zip((6, 7), sims)))
    for n in (6, 7):
        sim, mj = record(f"tri_n{n}_si"), record(f"tri_n{n}_mu")
        a, b = first_second_max(sim, "lambda_dot"), float(np.max(np.abs(mj["lambda_dot"])))
        f[f"n{n}.lambda_dot_1s.simplified"] = (a, f"{a:.0f}")
        f[f"n{n}.lambda_dot.mujoco"] = (b, f"{b:.0f}")
    rec = record("single_n8_mj")
    m = robot_metrics(rec)[0]
    f["n8.single.outcome"] = (rec.meta.get("completed", True), outcome(rec))
    f["n8.single.mean_ct"] = (m["mean_last_10s"]["cross_track"],
                              _signed(m["mean_last_10s"]["cross_track"], ".3f"))
    f["n8.single.mean_vt"] = (m["mean_last_10s"]["vt"], f"{m['mean_last_10s']['vt']:.3f}")
    m12 = robot_metrics(record("tri_n12_mu"))
    sync12 = max(abs(r["final"]["sync_err"]) for r in m12)
    ct12 = max(abs(r["mean_last_10s"]["cross_track"]) for r in m12)
    f["n12.final_sync"] = (sync12, f"{sync12:.4f}")
    f["n12.mean_ct"] = (ct12, f"{ct12:.3f}")
    return f


def g_physics_step() -> Facts:
    ref, half, coarse = record("tri_mj"), record("tri_mj_halfstep"), record("tri_mj_2ms")
    d_ct = float(np.abs(last_mean(ref, "cross_track") - last_mean(half, "cross_track")).max())
    d_vt = float(np.abs(last_mean(ref, "vt") - last_mean(half, "vt")).max())
    return {"step.half.outcome": (half.meta.get("completed", True), outcome(half)),
            "step.half.d_mean_ct_mm": (d_ct, f"{1e3 * d_ct:.1f}"),
            "step.half.d_mean_vt": (d_vt, f"{d_vt:.4f}"),
            "step.2ms.outcome": (failure_time(coarse), outcome(coarse))}


GROUPS: dict[str, Callable[[], Facts]] = {
    "transfer": g_transfer, "model_derivatives": g_model_derivatives, "jerk": g_jerk,
    "turning": g_turning, "servo": g_servo, "coulomb": g_coulomb, "other_n": g_other_n,
    "physics_step": g_physics_step,
}
def compute(groups=None) -> dict[str, dict]:
    """{key: {"value", "text", "group"}} for the named groups (all by default)."""
    out = {}
    for name in groups or GROUPS:
        t0 = time.perf_counter()
        for key, (value, text) in GROUPS[name]().items():
            out[key] = {"value": value, "text": text, "group": name}
        print(f"group {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out


# ------------------------------------------------------------------------------------------
# The documents' marks
# ------------------------------------------------------------------------------------------


def documents() -> list[Path]:
    """Every file that may quote facts: README.md and the pages of docs/ (not the generated
    reports under docs/envelope/)."""
    return [README, *sorted(DOCS.glob("*.md"))]


def read_documents() -> dict[str, str]:
    """name (relative to the root, e.g. ``docs/transfer.md``) -> text, for every document."""
    return {p.relative_to(ROOT).as_posix(): p.read_text(encoding="utf-8") for p in documents()}


def marks(text: str) -> dict[str, list[str]]:
    """key -> the texts a document prints for it (a key may be quoted more than once)."""
    found: dict[str, list[str]] = {}
    for m in MARK.finditer(text):
        found.setdefault(m.group(1), []).append(m.group(2))
    return found


def all_marks(texts: dict[str, str]) -> dict[str, list[str]]:
    """key -> the texts every document prints for it, over all the documents."""
    found: dict[str, list[str]] = {}
    for text in texts.values():
        for key, quoted in marks(text).items():
            found.setdefault(key, []).extend(quoted)
    return found


def check_readme(readme: str, facts: dict[str, dict], *, name: str = "README") -> list[str]:
    """Problems in one document (``name`` says which): a mark with no fact, or whose text
    differs from the fact's."""
    problems = []
    for key, texts in marks(readme).items():
        if key not in facts:
            problems.append(f"{name} marks {key!r}, which docs/readme_numbers.json does not have")
            continue
        for t in texts:
            if t != facts[key]["text"]:
                problems.append(f"{name} {key}: {t!r}, the tree gives {facts[key]['text']!r}")
    return problems


def check_documents(texts: dict[str, str], facts: dict[str, dict]) -> list[str]:
    """Problems over every document (``read_documents()``), each naming its file."""
    return [p for name, text in texts.items() for p in check_readme(text, facts, name=name)]


def rewrite_readme(readme: str, facts: dict[str, dict]) -> str:
    return MARK.sub(lambda m: (f"<!--n:{m.group(1)}-->{facts[m.group(1)]['text']}<!--/n-->"
                               if m.group(1) in facts else m.group(0)), readme)


def load_results(path: Path = RESULTS) -> dict[str, dict]:
    return json.loads(path.read_text(encoding="utf-8"))["facts"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="compare README.md's and docs/*.md's marks with the JSON; no runs")
    ap.add_argument("--readme", action="store_true",
                    help="also rewrite the marked numbers of README.md and docs/*.md")
    ap.add_argument("--groups", help="comma-separated subset to compute and print (writes nothing)")
    args = ap.parse_args(argv)
    texts = read_documents()
    if args.check:
        problems = check_documents(texts, load_results())
        print("\n".join(problems) or "the marked numbers of README.md and docs/*.md match docs/readme_numbers.json")
        return 1 if problems else 0
    groups = args.groups.split(",") if args.groups else None
    facts = compute(groups)
    for key, f in facts.items():
        print(f"{key:40s} {f['text'].strip()}")
    if groups:
        return 0
    import mujoco
    data = {"generated_by": "python experiments/readme_numbers.py",
            "versions": {"mujoco": mujoco.__version__, "numpy": np.__version__},
            "facts": facts}
    tmp = RESULTS.with_name(RESULTS.name + ".part")
    tmp.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    tmp.replace(RESULTS)
    print(f"wrote {RESULTS.relative_to(ROOT)}")
    if args.readme:
        for name, text in texts.items():
            new = rewrite_readme(text, facts)
            if new != text:
                (ROOT / name).write_text(new, encoding="utf-8")
                print(f"rewrote {name} ({len(marks(text))} marked facts)")
        missing = sorted(set(facts) - set(all_marks(texts)))
        print(f"not quoted anywhere: {', '.join(missing) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
