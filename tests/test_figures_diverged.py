"""Figures where a run diverged, a curve spikes or a point is an outlier: the bounded curves set the
axes, the rest is clipped and labelled (issue 27, item 18). Constructed data, no co-simulation."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

KEYS = ("lqg", "qlqg", "qlqg_integral", "pid")
LABELS = {"lqg": "LQG/LTR", "qlqg": "QLQG/LTR", "qlqg_integral": "QLQG/LTR + integral",
          "pid": "PID + Coulomb feed-forward"}
#: The PID's derivative kick of the constructed 50 deg step [N.m] (10 samples), and the others' peak.
KICK_NM, BODY_NM = 40.0, 3.0


def _run(t, r, y, u):
    r = np.broadcast_to(np.asarray(r, float), t.shape).copy()
    return SimpleNamespace(t=t, r=r, y=y, u=u, x2=np.zeros_like(t))


def _diverging(t, r):
    """A response that settles, plus an oscillation growing as exp(14 t) (the stage's LQG/LTR pole)."""
    return r * (1.0 - np.exp(-t / 0.1)) + 1e-9 * r * np.exp(14.0 * t) * np.sin(60.0 * t)


def _settling(t, r, tau):
    return r * (1.0 - np.exp(-t / tau))


def _step_runs(t, deg, plant_scale=1.0):
    """The four controllers' steps: LQG/LTR diverges, the PID kicks at the start."""
    a = math.radians(deg)
    runs = {}
    for k, key in enumerate(KEYS):
        y = _diverging(t, a) if key == "lqg" else _settling(t, a, 0.1 + 0.05 * k * plant_scale)
        u = BODY_NM * deg / 50.0 * np.exp(-t / 0.2) * np.sin(10 * t)
        if key == "pid":
            u[1:11] = KICK_NM * deg / 50.0
        runs[key] = _run(t, a, y, u)
    return runs


@pytest.fixture(scope="module")
def data():
    """Section 7's data as :func:`qlqg.studies.comparison.comparison_study` gives it (traces and settings)."""
    t3 = np.arange(3001) * 1e-3
    traces = {key: {} for key in KEYS}
    for deg in (0.5, 5.0, 50.0):
        for key, run in _step_runs(t3, deg).items():
            traces[key][f"step_{deg:g}"] = run
        for sc in (0.7, 1.3):
            for key, run in _step_runs(t3, deg, sc).items():
                traces[key][f"mismatch_{sc:g}_{deg:g}"] = run
    t35, a5 = np.arange(3501) * 1e-3, math.radians(5.0)
    for name, sign in (("plus", 1.0), ("minus", -1.0)):
        for key in KEYS:
            y = a5 - sign * 0.01 * a5 * (t35 >= 1.5) * (1 - np.exp(-(t35 - 1.5).clip(0) / 0.1))
            if key == "lqg":
                y = a5 + 1e-12 * np.exp(14.0 * t35) * np.sin(60.0 * t35)
            traces[key][f"disturbance_{name}"] = _run(t35, a5, y, np.zeros_like(t35))
    t15, a1 = np.arange(15001) * 1e-3, math.radians(1.0)
    for key in KEYS:
        r = a1 * np.sin(2 * np.pi * 0.1 * t15)
        y = r + (1e-12 * np.exp(2.0 * t15) if key == "lqg" else 0.02 * a1 * np.sin(t15))
        traces[key]["sine"] = SimpleNamespace(t=t15, r=r, y=y, u=np.zeros_like(t15), x2=np.zeros_like(t15))
    return {"controllers": LABELS, "steps": {key: {} for key in KEYS}, "traces": traces,
            "settings": {"h_s": 1e-3, "step_time_s": 3.0, "mismatch": [0.7, 1.3],
                         "disturbance": {"deg": 5.0, "tau_d_Nm": 0.2, "t_s": 1.5, "stop_s": 3.5},
                         "sine": {"deg": 1.0, "hz": 0.1, "stop_s": 15.0}}}


def _texts(ax):
    return [t.get_text() for t in ax.texts]


def _legend_labels(fig):
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def _bounded_range(runs, f):
    """(min, max) over the runs that did not diverge of f(run)."""
    vals = np.concatenate([f(run) for key, run in runs.items() if key != "lqg"])
    return float(vals.min()), float(vals.max())


def test_compare_steps_axes_are_set_by_the_bounded_runs(data):
    # the stage: LQG/LTR's runs grew to 1e19 and every other curve was a flat line at 0
    from qlqg.report.comparison import steps_figure

    fig = steps_figure(data)
    axes = np.array(fig.axes).reshape(2, 3)
    for j, deg in enumerate((0.5, 5.0, 50.0)):
        runs = {k: data["traces"][k][f"step_{deg:g}"] for k in KEYS}
        lo, hi = _bounded_range(runs, lambda r: r.y / math.radians(deg))
        ylim = axes[0, j].get_ylim()
        # the bounded curves fit with their margin; the diverged one (1e9 x r) does not set the axis
        assert ylim[0] <= lo and ylim[1] >= hi and ylim[1] - ylim[0] <= 1.2 * (hi - lo), (deg, ylim, lo, hi)
        assert any(t.startswith("LQG/LTR diverged") for t in _texts(axes[0, j])), _texts(axes[0, j])
        assert any(t.startswith("LQG/LTR diverged") for t in _texts(axes[1, j]))
    assert "LQG/LTR (diverged)" in _legend_labels(fig)
    assert "LQG/LTR" not in _legend_labels(fig)          # it diverged in every panel


def test_compare_steps_torque_axis_clips_the_pid_kick_and_writes_its_peak(data):
    # the robot with integral action: the PID's 41 N.m kick at t = 0 scaled the panel, the others'
    # 3 N.m were a line at the bottom
    from qlqg.report.comparison import steps_figure

    fig = steps_figure(data)
    torque = np.array(fig.axes).reshape(2, 3)[1, 2]          # 50 deg
    runs = {k: data["traces"][k]["step_50"] for k in KEYS}
    others = max(float(np.max(np.abs(r.u))) for k, r in runs.items() if k not in ("lqg", "pid"))
    body = float(np.max(runs["pid"].u[20:]))                  # the PID after its kick
    lo, hi = torque.get_ylim()
    assert hi >= max(others, body) and hi < KICK_NM / 4, (lo, hi)
    assert f"PID + Coulomb feed-forward: peak {KICK_NM:.3g} N.m at t = 0.001 s" in _texts(torque)


def test_compare_disturbance_and_mismatch_axes_ignore_the_diverged_run(data):
    from qlqg.report.comparison import disturbance_figure, mismatch_figure

    fig = disturbance_figure(data)
    for ax, name in zip(fig.axes, ("plus", "minus")):
        runs = {k: data["traces"][k][f"disturbance_{name}"] for k in KEYS}
        lo, hi = _bounded_range(runs, lambda r: np.degrees(r.r - r.y)[r.t >= 1.0])
        ylim = ax.get_ylim()
        assert ylim[0] <= lo and ylim[1] >= hi and ylim[1] - ylim[0] < 1.0, ylim     # degrees, not 1e23
        assert any(t.startswith("LQG/LTR diverged") for t in _texts(ax))
    assert "LQG/LTR (diverged)" in _legend_labels(fig)
    fig = mismatch_figure(data)
    for ax in fig.axes:
        assert ax.get_ylim()[1] < 2.0 and any(t.startswith("LQG/LTR diverged") for t in _texts(ax))


def test_compare_sine_keeps_the_command_in_view(data):
    from qlqg.report.comparison import sine_figure

    fig = sine_figure(data)
    lo, hi = fig.axes[0].get_ylim()
    assert lo < -0.99 and hi > 0.99 and hi < 2.0                          # the 1 deg command
    assert any(t.startswith("LQG/LTR diverged") for t in _texts(fig.axes[1]))


def test_compare_figures_count_the_controllers_they_draw(data):
    # the undamped gear without a PID baseline: "Steps: the four controllers" over three curves
    from qlqg.report.comparison import disturbance_figure, mismatch_figure, sine_figure, steps_figure

    figures = (steps_figure, disturbance_figure, sine_figure, mismatch_figure)
    for draw in figures:
        assert "the four controllers" in draw(data)._suptitle.get_text()
    three = dict(data, traces={k: v for k, v in data["traces"].items() if k != "pid"},
                 left_out={"pid": "no PID baseline was built"})
    for draw in figures:
        fig = draw(three)
        title = fig._suptitle.get_text()
        assert "four" not in title and "3 controllers (PID + Coulomb feed-forward left out)" in title, title
        assert not [t for t in _legend_labels(fig) if t.startswith("PID")]
    assert "T_c x 0.7 and x 1.3 of the designed one" in mismatch_figure(three)._suptitle.get_text()


# ------------------------------------------------------------------------------ Fig. 7, 8, specs

@pytest.fixture(scope="module")
def stage_unstable_lqg():
    """The precision stage with the LQG/LTR baseline of ``linear_gain = 1`` N.m.s/rad (main before the
    design-time gate): its loop is unstable while the load slides."""
    import dataclasses

    import design
    from design.qlqg import lqg_ltr_design

    p = design.servo_plant(J_m=2e-6, B_m=5e-6, N_G=8, K_G=1500, J_L=2e-3, T_c=0.02)
    d = design.design(p, specs=False)
    tfl, lqg = lqg_ltr_design(p, design.DesignOptions(linear_gain=1.0))
    return dataclasses.replace(d, tfl=tfl, lqg_ltr=lqg)


def _sliding_rate(d):
    from design.statistics import compensated_plant_matrix

    p = d.plant
    A = compensated_plant_matrix(p.N(np.zeros(1)), p.N(d.lqg_ltr.linear_gain), p.B, p.C, d.lqg_ltr.G, d.H)
    return float(np.max(np.linalg.eigvals(A).real))


W = np.logspace(-2, 4, 300)


def test_fig07_caption_says_why_the_lqg_loop_has_no_operating_point(stage_unstable_lqg, tmp_path):
    # the stage's Fig. 7 was empty and captioned "(the load sticks)": its loop is unstable while the
    # load slides, and its own statistics drive the describing gain there
    from qlqg.report import figures as F

    d = stage_unstable_lqg
    rate = _sliding_rate(d)
    assert rate > 0
    fig = F.fig07(d, tmp_path / "f7.png", W)
    caption = " ".join(t.get_text() for t in fig.texts).replace("\n", " ")
    assert "sticks" not in caption, caption
    assert "unstable while the load slides" in caption and f"{rate:+.3g} 1/s at N_c = 0" in caption, caption
    assert "R = 1e-01, 1e-04, 1e-07: not drawn" in caption
    ax = fig.axes[0]
    assert not [ln for ln in ax.get_lines() if ln.get_label().startswith("R = ")]
    assert "no LQG/LTR operating point to draw (see below)" in _texts(ax)
    _below_the_x_labels(fig, fig.texts[-1], [ax])


def _below_the_x_labels(fig, note, axes):
    """The footnote lies below every x label and tick label of ``axes`` (and inside the figure)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)           # the figure was saved and closed: draw it again
    canvas.draw()
    r = canvas.get_renderer()
    box = note.get_window_extent(r)
    assert box.y0 >= 0, box
    for ax in axes:
        for label in [ax.xaxis.label, *ax.get_xticklabels()]:
            if label.get_text():
                assert box.y1 <= label.get_window_extent(r).y0 + 0.5, (note.get_text()[:40], label.get_text())


def test_specs_figure_promises_lqg_red_only_when_drawn_and_its_note_clears_the_labels(stage_unstable_lqg,
                                                                                        tmp_path):
    from qlqg.report import figures as F

    fig = F.fig_specs(stage_unstable_lqg, tmp_path / "fs.png", W)
    axS, axT = fig.axes[:2]
    red = [ln for ax in (axS, axT) for ln in ax.get_lines() if ln.get_label().startswith("LQG/LTR")]
    title = fig._suptitle.get_text()
    assert not red and "LQG/LTR red" not in title and "no LQG/LTR loop: see below" in title, title
    note = [t for t in fig.texts if "not drawn" in t.get_text()]
    assert len(note) == 1
    _below_the_x_labels(fig, note[0], [axS, axT])


def test_step_figures_of_the_report_clip_a_diverged_experiment(tmp_path):
    """Fig. 8 of the stage: three diverged LQG/LTR steps at 1e13 x r; now their start is drawn, the
    axis holds the response scale and each curve says it diverged."""
    from qlqg.cosim.metrics import step_metrics
    from qlqg.report import figures as F
    from qlqg.studies.experiments import Experiment

    t = np.arange(2001) * 1e-3
    exps = []
    for deg in (0.5, 5.0):
        a = math.radians(deg)
        for c, y in (("lqg", _diverging(t, a)), ("qlqg", _settling(t, a, 0.1))):
            r = np.full_like(t, a)
            exps.append(Experiment(c, deg, t, r, y, 0.01 * (y - r), step_metrics(t, r, y)))
    assert {e.status for e in exps if e.controller == "lqg"} == {"diverged"}
    fig = F._steps(exps, "lqg", "Fig. 8", tmp_path / "f8.png")
    q = F._steps(exps, "qlqg", "Fig. 13", tmp_path / "f13.png")
    ax = fig.axes[0]
    assert ax.get_ylim()[1] < 5.0, ax.get_ylim()         # the response scale, where they left it
    assert {"r = 0.5 deg (diverged)", "r = 5 deg (diverged)"} <= set(ax.get_legend_handles_labels()[1])
    assert sum(t.startswith("r = ") and "diverged" in t for t in _texts(ax)) == 2
    assert not _texts(q.axes[0]) and q.axes[0].get_ylim()[1] < 1.2      # nothing diverged: as before


# ------------------------------------------------------------------------------ validation_sigma.png

def _vpoint(controller, R, pred, ratio):
    q = lambda v: {"mean": v, "ci95": [0.8 * v, 1.2 * v]}  # noqa: E731
    sim = pred * ratio
    return {"controller": controller, "R": R,
            "predicted": {"sigma_x2": pred, "sigma_z2": pred, "describing_gain": 0.1 / pred},
            "simulated": {"sigma_x2": q(sim), "sigma_z2": q(sim), "describing_gain": q(0.1 / sim)}}


def test_validation_ratio_panels_are_set_by_the_bulk_and_mark_the_outliers(tmp_path):
    # the robot: ratios 9.28e4 and 8.2 at R = 1e-6 (a failed prediction) flattened 0.64 ... 1.6 to 0
    from qlqg.report.validation_figures import _sigma_figure

    ratios = {("qlqg", 1e-1): 0.65, ("qlqg", 1e-4): 0.89, ("qlqg", 1e-6): 9.28e4,
              ("lqg", 1e-1): 0.64, ("lqg", 1e-4): 0.92, ("lqg", 1e-6): 8.23}
    pts = [_vpoint(c, R, 60 * R ** 0.5, q) for (c, R), q in ratios.items()]
    fig = _sigma_figure(pts, tmp_path / "v.png")
    rx = fig.axes[3]                                        # sigma_x2: simulated / predicted
    lo, hi = rx.get_ylim()
    bulk = [q for q in ratios.values() if q < 2]
    assert lo <= min(bulk) and hi >= max(bulk) and lo <= 1.0 <= hi and hi < 8.0, (lo, hi)
    assert {"9.28e+04", "8.23"} <= set(_texts(rx)), _texts(rx)
    gain = fig.axes[5]              # the describing gain: ratios 1/q, the outliers near 0 in view
    assert gain.get_ylim()[0] == 0.0 and 1.6 < gain.get_ylim()[1] < 10 and not _texts(gain)
# ------------------------------------------------------------------------------ the sweep's figure

def _sweep_table(tmp_path):
    from qlqg.studies.sweep.sweep import RESULT_COLUMNS, ResultFile, read_results

    path = tmp_path / "s.csv"
    with ResultFile(path) as f:
        for c in ("qlqg", "lqg"):
            for a in (0.5, 5.0, 50.0):
                row = {k: 1.0 for k in RESULT_COLUMNS}
                row.update(case_id=f"{c}{a}", controller=c, amplitude_deg=a, sample=0, status="ok", error="",
                           fmus="f", design="d0", stop_time=2.0, overshoot_pct=2.0, settling_time_s=0.4,
                           steady_state_error=0.001, iae_s=0.1)
                if c == "lqg" and a > 1.0:       # the stage's: LQG/LTR diverged, no metric
                    row.update(status="diverged", **{m: float("nan") for m in
                                                     ("overshoot_pct", "settling_time_s", "steady_state_error",
                                                      "iae_s")})
                f.write(row)
    return read_results(path)


def test_sweep_metrics_figure_marks_diverged_cases_and_keeps_its_axes(tmp_path):
    # the stage's sweep: LQG/LTR's cases at 8e14 % overshoot set every panel's axis
    from qlqg.report.sweep_figures import draw_metrics_vs_amplitude

    fig = draw_metrics_vs_amplitude(_sweep_table(tmp_path))
    title = fig._suptitle.get_text()
    assert "2 diverged case(s) marked v at the top" in title and "failed" not in title, title
    for ax in fig.axes:
        labels = ax.get_legend_handles_labels()[1]
        assert "LQG/LTR diverged (no metric)" in labels, labels
        marks = [ln for ln in ax.get_lines() if ln.get_label() == "LQG/LTR diverged (no metric)"][0]
        assert sorted(marks.get_xdata()) == [5.0, 50.0]
        # at the top of the panel (axes coordinates in y): they have no value to set the axis with
        assert all(0.9 < y <= 1.0 for y in marks.get_ydata()) and marks.get_transform() == ax.get_xaxis_transform()
    overshoot = fig.axes[0]
    assert overshoot.get_ylim()[1] < 10.0          # the one bounded value, 2 %


def test_validation_figures_take_a_stuck_load_and_say_what_they_cannot_draw(tmp_path):
    # a box servo's short Monte Carlo (issue 27 corpus, seed 27 draw 0): the LQG/LTR loop's load
    # sticks all run at R = 1e-7 (no measured describing gain: null) and the QLQG/LTR loop has
    # no stationary prediction there; the figures failed the whole study with a TypeError
    import json
    from pathlib import Path

    from qlqg.report.validation_figures import make_validation_figures

    data = json.loads((Path(__file__).parent / "data" / "validation_stuck_points.json").read_text())
    pts = [p for p in data["points"] if p["prediction"] == "ok"]
    gone = [{"controller": p["controller"], "R": p["R"], "reason": p["prediction_reason"]}
            for p in data["points"] if p["prediction"] != "ok"]
    assert gone and any(p["simulated"]["describing_gain"]["mean"] is None for p in pts)
    from qlqg.report.validation_figures import _hist_figure

    figs = make_validation_figures({"points": pts, "not_drawn": gone}, tmp_path)
    assert all(p.is_file() for p in figs.values())
    hist = _hist_figure(pts, tmp_path / "h.png", gone)
    texts = [t.get_text() for ax in hist.axes for t in ax.texts]
    assert any(t.startswith("not drawn:") and "stationary prediction" in t.replace("\n", " ") for t in texts)
