"""The figures hold what an engineer needs to read them (named artists, bound lines, captions),
and the report states R beside sigma_z2, the tolerance of every verdict and the paper's curves."""
from __future__ import annotations

import numpy as np
import pytest

from cosim_support import built


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    import design
    from qlqg.studies.experiments import run_experiments

    b = built(tmp_path_factory)
    d = design.read_design(b / "design.json")
    exps = run_experiments(b, out_dir=tmp_path_factory.mktemp("exps"))
    return d, exps, tmp_path_factory.mktemp("figs")


W = np.logspace(-2, 4, 600)


def test_fig07_styles_and_the_caption_on_coinciding_curves(made):
    from qlqg.report import figures as F

    d, _, out = made
    fig = F.fig07(d, out / "f7.png", W)
    lines = [ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("R = ")]
    assert len(lines) == 3
    assert len({ln.get_linestyle() for ln in lines}) == 3 and len({ln.get_marker() for ln in lines}) == 3
    caption = " ".join(t.get_text() for t in fig.texts)
    assert "R = 1e-01 and R = 1e-04 coincide to the eye" in caption
    assert (out / "f7.png").read_bytes()[:4] == b"\x89PNG"


def test_fig09_says_when_its_curves_coincide(made):
    """The designed N_c, the Coulomb RIDF and the synthesized f's RIDF lie on one line for the
    paper's design (the report: ratio 1.000000): the figure says so rather than showing one curve."""
    from qlqg.report import figures as F

    d, _, out = made
    fig = F.fig09(d, out / "f9.png")
    assert {ln.get_label() for ln in fig.axes[0].get_lines()} >= {
        "designed $N_c(\\sigma_{z2})$ (operating points)", "RIDF of the synthesized f (check)"}
    caption = " ".join(t.get_text() for t in fig.texts)
    assert "The curves coincide" in caption and "the Coulomb RIDF within" in caption
    assert "the synthesized f's RIDF within" in caption
    assert (out / "f9.png").read_bytes()[:4] == b"\x89PNG"


def test_fig12_colormap_colorbar_target_and_crossover_panel(made):
    from qlqg.report import figures as F

    d, _, out = made
    fig = F.fig12(d, out / "f12.png", W)
    main, zoom, cbar = fig.axes
    assert cbar.get_ylabel() == "command intensity R (operating point)"
    assert "target loop $G_f$" in main.get_legend_handles_labels()[1]
    assert zoom.get_title().startswith("near crossover")
    r_lines = [ln for ln in zoom.get_lines() if ln.get_label().startswith("R = ")]
    assert len(r_lines) == len(d.operating_points)
    colors = [tuple(ln.get_color()) for ln in r_lines]
    assert len(set(colors)) == len(colors)                      # one color per R
    assert "coincide within 0.05 dB" in fig._suptitle.get_text()


def test_fig10_legend_off_the_step_and_readable_ticks(made):
    from qlqg.report import figures as F

    d, _, out = made
    fig = F.fig10(d, out / "f10.png")
    fig.canvas.draw()
    # no legend covers a curve: no drawn point of any line lies inside any legend's box
    # (the step at x = 0 was hidden under a legend wider than half the panel)
    legends = [leg for leg in [*fig.legends, *(a.get_legend() for a in fig.axes)] if leg is not None]
    assert legends
    for ax in fig.axes:
        for ln in ax.get_lines():
            x, y = (np.asarray(v, dtype=float) for v in ln.get_data())
            x, y = np.interp(np.linspace(0, x.size - 1, 20 * x.size), np.arange(x.size), x), \
                np.interp(np.linspace(0, x.size - 1, 20 * x.size), np.arange(x.size), y)
            pts = ax.transData.transform(np.column_stack([x, y]))
            for leg in legends:
                box = leg.get_window_extent()
                inside = ((pts[:, 0] > box.x0) & (pts[:, 0] < box.x1)
                          & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1))
                assert not inside.any(), (ln.get_label(), pts[inside][:3])
    labels = [t.get_text() for t in fig.axes[1].get_xticklabels() if t.get_text()]
    assert len(labels) <= 7 and max(len(s) for s in labels) <= 5, labels


def test_specs_figure_draws_the_bounds_of_specs_3_and_4(made):
    from qlqg.report import figures as F

    d, _, out = made
    fig = F.fig_specs(d, out / "fs.png", W)
    axS, axT = fig.axes[:2]
    s3 = [ln for ln in axS.get_lines() if ln.get_label().startswith("spec 3")]
    s4 = [ln for ln in axT.get_lines() if ln.get_label().startswith("spec 4")]
    assert len(s3) == len(s4) == 1
    assert list(s3[0].get_ydata()) == [-20.0, -20.0] and s3[0].get_xdata()[-1] == 1.0
    assert list(s4[0].get_ydata()) == [-20.0, -20.0] and s4[0].get_xdata()[0] == 100.0
    n_loops = len(d.operating_points) + 3
    # the loops, the bound and the 0 dB line
    assert len(axS.get_lines()) == n_loops + 2 and len(axT.get_lines()) == n_loops + 2
    assert {"LQG/LTR, R = 1e-01", "LQG/LTR, R = 1e-07"} <= set(axS.get_legend_handles_labels()[1])


def test_step_figures_show_u_beside_y(made):
    from qlqg.report import figures as F

    d, exps, out = made
    fig = F._steps(exps, "qlqg", "Fig. 13", out / "f13.png")
    ay, au = fig.axes
    assert au.get_ylabel() == "control signal u [N.m]"
    q = [e for e in exps if e.controller == "qlqg"]
    assert len(au.get_lines()) == len(q) == 3
    for e, ln in zip(q, au.get_lines()):
        np.testing.assert_array_equal(ln.get_ydata(), e.u)


def test_make_figures_writes_the_specs_figure_and_the_report_reads_right(made):
    from qlqg.report.figures import make_figures
    from qlqg.report.markdown import PAPER_FIGURES, render_report

    d, exps, out = made
    figs = make_figures(d, exps, out / "all")
    assert figs["specs"].name == "specs_sensitivity_bounds.png" and figs["specs"].is_file()
    text = render_report(d, exps, figures=figs, base=out / "all")
    assert "{'" not in text and "'rule'" not in text                 # no raw Python dict
    assert "G of the operating point R = 0.0001" in text
    # describing gains: R beside sigma_z2, in Table 1's order
    rows = [ln for ln in text.splitlines() if ln.startswith("| R | 1e-01")]
    assert rows and rows[-1].split("|")[2:9] == [f" {r} " for r in
                                                  ("1e-01", "1e-02", "1e-03", "1e-04", "1e-05", "1e-06", "1e-07")]
    assert "| sigma_z2 [rad/s] |" in text.split(rows[-1])[1].splitlines()[2]
    # every verdict of the claims table states its tolerance
    claims = text.split("### The paper's claims against the co-simulation")[1].split("\n\n")[1]
    lines = claims.splitlines()
    assert lines[0] == "| claim (paper) | measured | tolerance of the verdict | reproduced |"
    for ln in lines[2:]:
        assert ln.count("|") == 5 and ln.split("|")[3].strip(), ln
    assert "abs(t_s - 0.4 s) <= 0.1 s" in claims
    assert "unit describing gain" in text
    # figures next to the paper's description
    for k in (5, 7, 12, 13, "specs"):
        assert PAPER_FIGURES[k] in text


def _psi_rows(dG):
    """Psi table rows over rho = 0.1 ... 1e-4 at R = 1e-1 and 1e-7 with ΔG/G = dG[R](rho)."""
    rows = []
    for R in (1e-1, 1e-7):
        for q in (1e-1, 1e-2, 1e-3, 1e-4):
            rows.append({"rho": q, "R": R, "psi_ratio": 1e-3 * q ** 0.8, "dG_rel": dG[R](q), "dsigma_rel": -0.01,
                         "G_psi0": [10.0, 0.03, 9.9 if R > 1e-3 else 5.6, 0.001],
                         "G_exact": [10.0, 0.03, 9.9 if R > 1e-3 else 8.4, 0.001]})
    return rows


def test_psi_verdict_does_not_claim_that_dG_falls_where_it_does_not():
    # T_c = 0.2: ΔG/G at R = 1e-7 is 0.118, 0.271, 0.237, 0.163 over rho = 0.1 ... 1e-4 (slope -0.04),
    # yet the report read "Psi does vanish as rho -> 0: ... and ΔG/G as rho^-0.04 ... rho^0.51"
    from qlqg.report.method import _psi_lines

    falls = {1e-1: lambda q: 0.03 * q ** 0.5}
    text = " ".join(_psi_lines(_psi_rows({**falls, 1e-7: {1e-1: 0.118, 1e-2: 0.271, 1e-3: 0.237,
                                                             1e-4: 0.163}.get})))
    assert "rho^-0.04" not in text
    assert "does not fall with rho at R = 1e-07" in text and "11.8 % at rho = 0.1" in text, text
    assert "16.3 % at rho = 0.0001" in text
    text = " ".join(_psi_lines(_psi_rows({**falls, 1e-7: lambda q: 0.2 * q ** 0.2})))
    assert "ΔG/G falls at R = 1e-01, 1e-07 (as rho^0.20 ... rho^0.50" in text and "does not fall" not in text, text


def _vpoint(controller, R, pred, sim):
    q = lambda v: {"mean": v, "ci95": [0.8 * v, 1.2 * v]}  # noqa: E731
    return {"controller": controller, "R": R,
            "predicted": {"sigma_x2": pred, "sigma_z2": pred, "describing_gain": 0.1 / pred},
            "simulated": {"sigma_x2": q(sim), "sigma_z2": q(sim), "describing_gain": q(0.1 / sim)}}


@pytest.mark.parametrize("Rs", [(1e-3,), (1e-1, 1e-4, 1e-7)])
def test_validation_sigma_figure_is_readable_for_one_R_too(tmp_path, Rs):
    # `qlqg validate --R 1e-3`: the R axis spanned 1e-3 ... 1.08e-3, its minor tick labels ran
    # together, the top and bottom panels put the point at opposite edges, the prediction was invisible
    from qlqg.report.validation_figures import _sigma_figure

    pts = [_vpoint(c, R, 60 * R ** 0.5, 63 * R ** 0.5) for c in ("qlqg", "lqg") for R in Rs]   # as sigma_x2
    fig = _sigma_figure(pts, tmp_path / "s.png")
    fig.canvas.draw()
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        assert lo < min(Rs) / 1.5 and hi > max(Rs) * 1.5 and np.log10(hi / lo) > 1.0, (lo, hi)
        boxes = [t.get_window_extent() for t in ax.get_xticklabels(which="both")
                 if t.get_text() and t.get_visible()]
        boxes = [b for b in boxes if b.width > 0]
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                assert not a.overlaps(b), [t.get_text() for t in ax.get_xticklabels(which="both")]
    top = fig.axes[0]
    legends = [leg for leg in [*fig.legends, *(a.get_legend() for a in fig.axes)] if leg is not None]
    assert len(legends) == 1 and len(legends[0].get_texts()) == 4      # predicted, co-simulated x 2
    box = legends[0].get_window_extent()                # the legend covers no point or bar
    for seg in [*top.get_lines(), *top.collections]:
        xy = seg.get_xydata() if hasattr(seg, "get_xydata") else np.concatenate([p.vertices for p in seg.get_paths()])
        pts = top.transData.transform(np.asarray(xy, dtype=float))
        assert not ((pts[:, 0] > box.x0) & (pts[:, 0] < box.x1) & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1)).any()
    pred = [ln for ln in top.get_lines() if ln.get_label().endswith("predicted (Eq. 35)")]
    assert len(pred) == 2 and all(ln.get_marker() not in (None, "None", "", " ") for ln in pred)
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


def test_validation_hist_figure_title_fits_for_one_panel(tmp_path):
    # one R and one compensator: the two-line title was cut at both sides of a 3.1 inch figure
    from qlqg.report.validation_figures import _hist_figure

    p = _vpoint("lqg", 1e-3, 2.0, 2.1)
    edges = np.linspace(-5, 5, 81)
    p["hist"] = {"edges_over_sigma_pred": list(edges), "zero_fraction": 0.0,
                 "counts_nonzero": [0, *np.round(1e4 * np.exp(-0.5 * (0.5 * (edges[1:] + edges[:-1])) ** 2)), 0]}
    fig = _hist_figure([p], tmp_path / "h.png")
    fig.canvas.draw()
    box, page = fig._suptitle.get_window_extent(), fig.bbox
    assert box.x0 >= page.x0 and box.x1 <= page.x1, (box, page)


def test_log_axes_over_many_decades_get_minor_ticks_at_2_and_5_only(tmp_path):
    """figures._save: a log axis spanning more than LEAN_LOG_DECADES gets its minor ticks (and
    grid) at 2 and 5 of each decade; a shorter log axis and a linear one keep matplotlib's."""
    from qlqg.report.figures import LEAN_LOG_DECADES, _lean_log_ticks, _plt

    plt = _plt()
    fig, (wide, narrow) = plt.subplots(2, 1, figsize=(8, 8))       # Bode-figure widths
    wide.loglog([1e-2, 1e4], [1.0, 10.0])
    narrow.semilogx([1.0, 10 ** (LEAN_LOG_DECADES - 0.5)], [0.0, 1.0])
    _lean_log_ticks(fig)
    minor = wide.xaxis.get_minorticklocs()
    lo, hi = wide.get_xlim()
    in_view = minor[(minor >= lo) & (minor <= hi)]
    mantissas = {round(float(v / 10 ** np.floor(np.log10(v))), 6) for v in in_view}
    assert mantissas == {2.0, 5.0}
    assert len(in_view) >= 2 * 6                   # two per decade over the six decades shown
    assert {round(float(v / 10 ** np.floor(np.log10(v))), 6) for v in narrow.xaxis.get_minorticklocs()
            if narrow.get_xlim()[0] <= v <= narrow.get_xlim()[1]} >= {2.0, 3.0, 5.0, 9.0}
    plt.close(fig)
