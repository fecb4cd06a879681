"""Section 8's sentences and figure (qlqg/report/sampled.py) on constructed study data: every sentence
is a function of the values it speaks of, for the cases that contradicted it (issue 27: no claim
judged, every case diverged, some diverged, a radius within rounding of 1). No build, no run:
the data is :func:`qlqg.studies.sampled.sampled_study`'s layout, filled by hand."""
from __future__ import annotations

import copy
import math
import re

import pytest

from qlqg.cosim.metrics import diverged_metrics

AMPS = (0.5, 5.0, 50.0)
RATES = (2000.0, 500.0)
#: The claims as the study names them: section 2's rows, less the compensator's name.
NAMES = {"qlqg": ["no overshoot for any input", "no steady-state error for any constant input",
                  "responses insensitive to the input magnitude", "settling time about 0.4 s"],
         "lqg": ["a steady-state error for constant inputs", "some overshoot for large input",
                 "very slow response for small input"]}


def _metrics(overshoot=0.0, settling=0.4, error=0.001):
    return {"overshoot_pct": overshoot, "settling_time_s": settling, "steady_state_error": error,
            "rise_time_s": 0.2, "settling_time_own_s": settling, "peak": 1.0 + overshoot / 100, "final": 1 - error,
            "status": "ok", "stuck": False}


def _case(kind, rate, delay, *, radius=0.999, rounding=1e-14, diverged=(), keeps=True, claims=None,
          encoder=False, limit=0.1):
    TS = 1.0 / rate
    m = {f"{a:g}": (diverged_metrics() if a in diverged else _metrics()) for a in AMPS}
    rest = None if 0.5 in diverged else {"at_rest": True, "load_span": 0.0, "torque_drift": 0.0,
                                         "torque_scatter": 1e-12, "ripple": 1e-12, "window_s": [2.0, 3.0]}
    return {"controller": kind, "rate_hz": rate, "TS": TS, "delay": delay, "encoder": encoder,
            "status": "diverged" if diverged else "ok", "spectral_radius": radius, "radius_rounding": rounding,
            "continuous_radius": radius, "margin": limit / TS, "friction_gains": {"s_c": 0.0, "s_p": 0.0},
            "metrics": m, "rest": rest, "ripple": math.nan if 0.5 in diverged else 1e-12,
            "rest_peak_to_peak": math.nan if 0.5 in diverged else 0.0,
            "claims": claims if claims is not None else {c: True for c in NAMES[kind]},
            "why": {c: "yes" for c in NAMES[kind]}, "keeps": keeps}


def _data(kind="qlqg", *, judged=True, cont_diverged=False, divergent=None, limit=0.1, **case):
    """One compensator's study: the continuous loop (its claims all reproduced, or none), and a case
    per rate and delay built by :func:`_case` with ``case``'s keywords."""
    cont_m = {f"{a:g}": (diverged_metrics() if cont_diverged else _metrics()) for a in AMPS}
    claims = {c: (None if cont_diverged else judged) for c in NAMES[kind]}
    regimes = [{"s_c": 0.0, "s_p": 0.0, "regime": "sliding", "outer": True, "R": None,
                "alpha": -1.5 if divergent is None else divergent, "omega": 0.0, "alpha_rounding": 1e-12,
                "stability": "stable" if divergent is None else "unstable", "where": "while the load slides"}]
    return {"rates_hz": list(RATES), "delays": [0, 1], "amplitudes_deg": list(AMPS), "encoder_counts": None,
            "holding_torque": 0.0025, "continuous_step": 1e-4, "integral": False, "claims": {kind: NAMES[kind]},
            "continuous": {kind: {"metrics": cont_m, "claims": claims, "status": "diverged" if cont_diverged else "ok",
                                  "why": {c: "yes" if judged else "no" for c in NAMES[kind]},
                                  "judged": [c for c, v in claims.items() if v]}},
            "regimes": {kind: regimes}, "divergent": {kind: regimes[0] if divergent is not None else None},
            "marginal": {kind: None},
            "stability_limit": {kind: {f"delay {d}": {"TS": 0.0 if divergent is not None else limit,
                                                      "friction_gains": {"s_c": 0.0, "s_p": 0.0}} for d in (0, 1)}},
            "cases": [_case(kind, f, d, limit=0.0 if divergent is not None else limit, **case)
                      for d in (0, 1) for f in RATES],
            "largest_TS": {kind: {"delay 0": 2e-3, "delay 1": 2e-3}}}


def _text(data):
    from qlqg.report.sampled import sampled_lines

    return "\n".join(sampled_lines(data))


def _case_rows(text):
    return [ln for ln in text.splitlines() if re.match(r"\| [0-9.]+ kHz \|", ln)]


def test_no_claim_judged_keeps_nothing_and_has_no_largest_ts():
    """The robot: "judged here: none", yet every row read "claims kept: yes" and "largest TS ...
    that keeps these claims: 2 ms" (the data as the study wrote it then: keeps = True)."""
    text = _text(_data("qlqg", judged=False))
    assert "so are judged here: none" in text
    rows = _case_rows(text)
    assert len(rows) == 4 and all(r.endswith("| not judged |") for r in rows), rows
    assert "| yes |" not in text
    line = next(ln for ln in text.splitlines() if ln.startswith("The largest TS of the grid"))
    assert "not judged (the continuous loop reproduces none" in line and "2 ms" not in line, line


def _assert_no_number_of_a_diverged_run(text):
    for bad in ("nan", "inf", "yes"):
        assert not re.search(rf"\b{bad}\b", text), bad


@pytest.mark.parametrize("radius", [0.999441, 1.02875])
def test_every_case_diverged_is_diverged_in_every_cell_and_sentence(radius):
    """The stage's LQG/LTR: every run diverged. With a linearization that calls it stable (the old
    pairs: 0.999441) the verdict must not read "Every case is stable"; with the loop's own
    divergent regime every case is unstable at every TS."""
    data = _data("lqg", cont_diverged=True, diverged=AMPS, radius=radius, keeps=None,
                 claims={c: None for c in NAMES["lqg"]}, divergent=14.1 if radius > 1 else None)
    text = _text(data)
    _assert_no_number_of_a_diverged_run(text)
    assert "The continuous loop diverged (at 0.5, 5, 50 deg), so none of the paper's step claims is judged" in text
    cont = next(ln for ln in text.splitlines() if ln.startswith("| continuous |"))
    assert cont.count("| diverged") == 4, cont                    # three amplitudes and the claims
    for row in _case_rows(text):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[5:] == ["diverged"] * 5, row                 # metrics x 3, ripple, claims
    assert "Every case is stable" not in text
    verdict = text.strip().splitlines()[-1]
    assert verdict.startswith("Every one of the 4 cases diverged in the simulation" if radius < 1 else
                              "Every one of the 4 cases is unstable"), verdict
    assert "every one of the 4 cases diverged in the simulation" in verdict.lower(), verdict
    if radius < 1:
        assert ("4 of them although their linearization is stable (spectral radius up to 0.999441 < 1): it "
                "does not describe those runs") in verdict
    else:
        assert verdict.startswith("Every one of the 4 cases is unstable in the linearization (largest "
                                  "spectral radius 1.02875 > 1)"), verdict
        assert "unstable at every TS: its continuous loop is unstable while the load slides" in text
        assert all("| unstable at every TS |" in r for r in _case_rows(text))
    lt = next(ln for ln in text.splitlines() if ln.startswith("The largest TS of the grid"))
    assert "not judged (the continuous loop diverged" in lt, lt
    assert "delay at 500 Hz: not judged: the loop diverged without delay and with the delay" in text


def test_some_cases_diverged_end_the_largest_ts_and_say_so():
    data = _data("qlqg")
    for c in data["cases"]:
        if c["rate_hz"] == 500.0:                      # the slowest rate diverged, with and without delay
            c.update(_case("qlqg", 500.0, c["delay"], diverged=(50.0,), keeps=None,
                           claims={k: None for k in NAMES["qlqg"]}))
    data["largest_TS"]["qlqg"] = {"delay 0": 5e-4, "delay 1": 5e-4}           # as the study finds them
    data["largest_TS_end"] = {"qlqg": {k: {"TS": 2e-3, "status": "diverged", "stability": "stable", "lost": [],
                                           "not_judged": []}
                                       for k in ("delay 0", "delay 1")}}
    text = _text(data)
    _assert_no_number_of_a_diverged_run(text.replace("| yes |", "|"))
    slow = [[c.strip() for c in r.strip("|").split("|")] for r in _case_rows(text) if r.startswith("| 0.5 kHz")]
    # the 50 deg run diverged, and so the case's claims; the 0.5 and 5 deg runs did not: their numbers
    assert all(r[7] == "diverged" and r[9] == "diverged" and r[5] != "diverged" for r in slow), slow
    fast = [r for r in _case_rows(text) if r.startswith("| 2 kHz")]
    assert all(r.endswith("| yes |") for r in fast), fast
    lt = next(ln for ln in text.splitlines() if ln.startswith("The largest TS of the grid"))
    assert lt.count("0.5 ms (2000 Hz) (at 2 ms the loop diverged)") == 2, lt
    assert "not judged: the loop diverged without delay and with the delay" in text
    verdict = text.strip().splitlines()[-1]
    assert verdict == ("2 of the 4 cases are stable in the linearization (largest spectral radius 0.999 < 1); "
                       "2 of the 4 cases diverged in the simulation, 2 of them although their linearization is "
                       "stable (spectral radius up to 0.999 < 1): it does not describe those runs."), verdict


def test_a_radius_within_rounding_of_1_is_not_judged():
    data = _data("qlqg", radius=1.0 - 1e-15, rounding=1e-13)
    text = _text(data)
    assert "Every case is stable" not in text and "< 1)" not in text.strip().splitlines()[-1]
    assert text.strip().splitlines()[-1] == ("Every one of the 4 cases is not judged: the spectral radius is 1 "
                                             "within rounding (1 - 1e-15, rounding 1e-13).")
    assert all("| 1 - 1e-15 (1 within rounding) |" in r for r in _case_rows(text))
    # one case judged stable beside three within rounding: the sentence counts both
    data["cases"][0].update(spectral_radius=0.99, radius_rounding=1e-14)
    verdict = _text(data).strip().splitlines()[-1]
    assert verdict.startswith("1 of the 4 cases is stable in the linearization (largest spectral radius 0.99 < 1); "
                              "3 of the 4 cases are not judged"), verdict


def test_the_stability_sentence_says_where_the_limit_is_against_the_grid():
    """"far beyond the grid, so ... the linear loop's stability is not the cause" was printed for
    any limit; a limit inside the grid says the rows beyond it are unstable."""
    from qlqg.report.sampled import stability_sentence

    data = _data("qlqg", limit=0.0218)
    assert stability_sentence(data, "qlqg").endswith("beyond the grid's longest TS (2 ms).")   # nothing lost
    data["cases"][0]["keeps"] = False
    outside = stability_sentence(data, "qlqg")
    assert "beyond the grid's longest TS (2 ms), so where a claim is lost below" in outside, outside
    inside = stability_sentence(_data("qlqg", limit=1e-3), "qlqg")
    assert "not the cause" not in inside and "inside the grid (its longest TS is 2 ms)" in inside, inside


def test_a_radius_prints_on_its_side_of_1():
    from qlqg.cosim.stability import format_radius

    for rho in (0.9999906, 1.0043, 1 - 4e-7, 1 + 3e-9, 0.982, 1.02, 0.999441):
        text = format_radius(rho)
        value = eval(text)                    # "1 - 9.4e-06" is an expression of the number it shows
        assert (value < 1) == (rho < 1) and value != 1.0, (rho, text)
        assert value == pytest.approx(rho, rel=5e-3), (rho, text)
    assert format_radius(0.999441, digits=6) == "0.999441"
    assert format_radius(1 - 9.4e-9, digits=6) == "1 - 9.4e-09"


def test_the_figure_clips_diverged_cases_and_draws_the_encoder():
    """A diverged case (here with the huge numbers an older run wrote beside its status) does not
    set the axes: it is an x on the top edge, named "diverged" in the legend; the encoder cases
    are drawn too."""
    import matplotlib.pyplot as plt

    from qlqg.report.sampled import sampled_axes

    data = _data("qlqg")
    big = copy.deepcopy(data["cases"][-1])
    big["metrics"]["50"] = dict(diverged_metrics(), overshoot_pct=8.2e14, settling_time_s=1e3)
    big["status"] = "diverged"
    data["cases"][-1] = big
    data["encoder_counts"] = 1024
    data["cases"] += [dict(copy.deepcopy(c), encoder=True) for c in data["cases"] if not c["encoder"]]
    fig, axes = sampled_axes(data)
    try:
        lo, hi = axes[0, 0].get_ylim()
        assert hi < 1.0, (lo, hi)                       # the finite overshoots are 0 %: no 8e14 axis
        assert axes[0, 1].get_ylim()[1] < 1.0           # nor a settling time of 1e3 s
        labels = [t.get_text() for t in axes[0, 0].get_legend().get_texts()]
        assert "QLQG/LTR: diverged (off scale)" in labels, labels
        assert "QLQG/LTR, no delay, encoder" in labels and "QLQG/LTR, one sample of delay, encoder" in labels
        marks = [ln for ln in axes[0, 0].get_lines() if ln.get_label() == "QLQG/LTR: diverged (off scale)"]
        assert set(marks[0].get_xdata()) == {500.0}        # the diverged case and its encoder twin
    finally:
        plt.close(fig)


def test_a_diverged_continuous_loop_draws_no_line():
    import matplotlib.pyplot as plt

    from qlqg.report.sampled import sampled_axes

    fig, axes = sampled_axes(_data("lqg", cont_diverged=True, diverged=AMPS, keeps=None,
                                   claims={c: None for c in NAMES["lqg"]}, divergent=14.1))
    try:
        labels = [t.get_text() for t in axes[0, 0].get_legend().get_texts()]
        assert "LQG/LTR continuous: diverged" in labels and "LQG/LTR continuous" not in labels, labels
        assert all(math.isfinite(v) for ax in axes.ravel() for v in ax.get_ylim())
    finally:
        plt.close(fig)


def test_keeps_and_the_largest_ts_judge_only_judged_claims_of_runs_that_did_not_diverge():
    from qlqg.studies.sampled import keeps, largest_ts

    assert keeps({"a": True, "b": False}, []) is None            # nothing judged: nothing kept or lost
    assert keeps({"a": None, "b": None}, ["a"]) is None           # a diverged case: no verdict
    assert keeps({"a": True, "b": False}, ["a"]) is True and keeps({"a": True, "b": False}, ["a", "b"]) is False
    rows = [{"TS": t, "keeps": k} for t, k in ((1e-3, True), (5e-5, True), (2e-3, None), (5e-4, True))]
    assert largest_ts(rows) == (1e-3, rows[2])                    # from the shortest TS up; the diverged one ends it
    assert largest_ts(rows[:2]) == (1e-3, None)
    assert largest_ts([{"TS": 1e-4, "keeps": False}]) == (None, {"TS": 1e-4, "keeps": False})


def test_the_largest_ts_names_what_ended_it():
    from qlqg.report.sampled import largest_ts_sentence

    data = _data("qlqg")
    data["largest_TS"]["qlqg"] = {"delay 0": 5e-4, "delay 1": None}
    data["largest_TS_end"] = {"qlqg": {"delay 0": {"TS": 2e-3, "status": "ok", "stability": "stable",
                                                   "lost": ["no overshoot for any input"], "not_judged": []},
                                       "delay 1": {"TS": 5e-4, "status": "diverged", "stability": "stable",
                                                   "lost": [], "not_judged": [], "why": {}}}}
    assert largest_ts_sentence(data, "qlqg").endswith(
        "no delay: 0.5 ms (2000 Hz) (at 2 ms it loses \"no overshoot for any input\"); "
        "one sample of delay: none of the grid (at 0.5 ms the loop diverged).")


def _marginal_qlqg():
    """The undamped servo's QLQG/LTR (B_m = 0: the loop leaves the gear's mode undamped), as the study
    wrote it before: the outer regime at -7.11e-14 1/s, ten radii 1 within rounding, two above 1
    beyond it (one sample of delay at 1 kHz and 500 Hz), every case "keeps" its claims."""
    data = _data("qlqg", radius=1.0 - 5.6e-16, rounding=2.6e-15)
    data["rates_hz"] = [2000.0, 1000.0, 500.0]
    data["cases"] = [_case("qlqg", f, d, radius=1.0 - 5.6e-16, rounding=2.6e-15) for d in (0, 1)
                     for f in data["rates_hz"]]
    for c in data["cases"]:
        if c["delay"] == 1 and c["rate_hz"] <= 1000.0:
            c.update(spectral_radius=1.0 + 1.8e-6 if c["rate_hz"] == 1000.0 else 1.00003, radius_rounding=1e-14)
    outer = dict(data["regimes"]["qlqg"][0], alpha=-7.11e-14, alpha_rounding=1.9e-12, omega=1870.0,
                 stability="marginal", where="while the load slides with the estimated speed beyond the table")
    data["regimes"]["qlqg"] = [outer]
    data["marginal"]["qlqg"] = outer
    data["stability_limit"]["qlqg"] = {f"delay {d}": {"TS": 1e-5, "friction_gains": {"s_c": 0.0, "s_p": 0.0}}
                                      for d in (0, 1)}
    data["largest_TS"]["qlqg"] = {"delay 0": 2e-3, "delay 1": 2e-3}
    return data


def test_a_row_not_told_stable_keeps_no_claim_whatever_its_data_says():
    """Rows 1 within rounding or above 1 beyond it read "claims kept: yes" (the undamped servo)."""
    text = _text(_marginal_qlqg())
    rows = _case_rows(text)
    assert rows and not any(r.endswith("| yes |") for r in rows), rows
    unstable = [r for r in rows if "1 + 1.8e-06" in r or "1.00003" in r]
    assert len(unstable) == 2 and all(r.endswith("| not judged (unstable in its linearization at this TS) |")
                                      for r in unstable), unstable
    within = [r for r in rows if r not in unstable]
    assert all("(1 within rounding)" in r and r.endswith("| not judged (its spectral radius is 1 within rounding) |")
               for r in within), within


def test_the_study_keeps_nothing_on_a_row_not_told_stable_and_ends_the_largest_ts_there():
    from qlqg.studies.sampled import _end, keeps, largest_ts

    judged = ["no overshoot for any input"]
    verdicts = {"no overshoot for any input": True}
    assert keeps(verdicts, judged, "stable") is True
    assert keeps(verdicts, judged, "not judged") is None and keeps(verdicts, judged, "unstable") is None
    assert keeps({"a": False, "b": None}, ["a", "b"]) is False          # a claim lost is lost
    assert keeps({"a": True, "b": None}, ["a", "b"]) is None            # not lost, not all kept
    data = _marginal_qlqg()
    rows = [c for c in data["cases"] if c["delay"] == 1]
    for c in rows:
        c["stability"] = "unstable" if c["spectral_radius"] > 1.0 + c["radius_rounding"] else "not judged"
        c["keeps"] = keeps(c["claims"], judged, c["stability"])
    best, end = largest_ts(rows)
    assert best is None and end["TS"] == 5e-4
    data["largest_TS"]["qlqg"] = {"delay 0": None, "delay 1": None}
    data["largest_TS_end"] = {"qlqg": {k: _end(end, judged) for k in ("delay 0", "delay 1")}}
    line = next(ln for ln in _text(data).splitlines() if ln.startswith("The largest TS of the grid"))
    assert "2 ms" not in line and line.count("none of the grid (at 0.5 ms its spectral radius is 1 within "
                                             "rounding, so its claims are not judged)") == 2, line


def test_a_marginal_regime_is_called_marginal_never_stable():
    from qlqg.report.sampled import stability_sentence

    data = _marginal_qlqg()
    data["regimes"]["qlqg"].append({"s_c": 54.56, "s_p": 0.0, "regime": "sliding", "outer": False, "R": None,
                                    "alpha": 22.1, "omega": 0.0, "alpha_rounding": 1e-12, "stability": "unstable",
                                    "where": "while the load slides in the table's segment |v| < 0.000916 rad/s"})
    text = _text(data)
    assert "is stable (largest real part -7.11e-14" not in text and "-7.11e-14 1/s; see" not in text
    assert "marginal: an undamped mode at 1.87e+03 rad/s, largest real part -7.1e-14 1/s within rounding (1.9e-12)" \
        in text
    sentence = stability_sentence(data, "qlqg")
    assert "stability is not judged" in sentence and "at every TS below" not in sentence, sentence
    assert "4 of the 6 cases are 1 within rounding" in sentence and \
        "2 of the 6 cases are above 1 beyond rounding (unstable in the linearization): 1 kHz, 0.5 kHz with one " \
        "sample of delay" in sentence, sentence
    assert all("| not judged (marginal) |" in r for r in _case_rows(text))


def test_a_marginal_loop_has_no_stability_limit():
    """A loop whose continuous modes are exactly undamped (no plant damping, no feedback): its largest
    real part is within rounding of 0, so no TS is told stable; with a little damping it is stable."""
    import numpy as np

    from qlqg.cosim.stability import LinearLoop
    from qlqg.studies.sampled import regimes, stability_limit

    def loop(b):
        A0 = np.array([[0.0, 1.0], [-4.0e6, -b]])               # the gear's mode at 2000 rad/s
        z = np.zeros((1, 2))
        return LinearLoop(A0, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]),
                          np.array([[0.0], [1.0]]), z, z.T, "lqg", (0.0,))

    r = regimes(loop(0.0))[0]
    assert r["stability"] == "marginal" and abs(r["alpha"]) <= r["alpha_rounding"], r
    assert r["omega"] == pytest.approx(2000.0, rel=1e-12)
    assert stability_limit(loop(0.0), None, 0) == (None, (0.0, 0.0))
    damped = regimes(loop(1.0))[0]
    assert damped["stability"] == "stable" and damped["alpha"] == pytest.approx(-0.5, rel=1e-9)


def test_a_stuck_run_is_stuck_in_the_table_and_the_figure_never_a_settling_time():
    """The stage's LQG/LTR at 0.5 deg: its load never moves (peak y/r 1.1e-06), yet its 'settling to its
    own final value' (0.007 s) was drawn as a point, with no "stuck" mark."""
    import matplotlib.pyplot as plt
    import numpy as np

    from qlqg.report.sampled import sampled_axes

    data = _data("lqg")
    held = dict(_metrics(error=0.9999989), settling_time_s=math.nan, settling_time_own_s=0.007, peak=1.13e-06,
                stuck=True)
    data["continuous"]["lqg"]["metrics"]["0.5"] = dict(held)
    for c in data["cases"]:
        c["metrics"]["0.5"] = dict(held)
    text = _text(data)
    cont = next(ln for ln in text.splitlines() if ln.startswith("| continuous |"))
    assert "| 0.00 / stuck / +100.00 |" in cont, cont
    assert all("| 0.00 / stuck / +100.00 |" in r for r in _case_rows(text))
    fig, axes = sampled_axes(data)
    try:
        own = axes[1, 0]
        drawn = [y for ln in own.get_lines() if ln.get_label().startswith("LQG/LTR,") for y in ln.get_ydata()]
        assert drawn and not np.any(np.isfinite(drawn)), drawn         # no settling time of a stuck load
        marks = [ln for ln in own.get_lines() if ln.get_label() == "LQG/LTR: stuck, never moves (no value)"]
        assert marks and set(marks[0].get_xdata()) == set(RATES)
        assert not any(ln.get_label() == "LQG/LTR continuous" for ln in own.get_lines())
        labels = [t.get_text() for t in axes[0, 0].get_legend().get_texts()]
        assert "LQG/LTR continuous: stuck" in labels and "LQG/LTR: stuck, never moves (no value)" in labels, labels
    finally:
        plt.close(fig)


def test_a_run_not_at_rest_has_no_ripple_at_rest():
    """The robot with integral action: the load held at 0.5 deg while the integrator ramps u from -0.027
    to -0.005 N.m; its "ripple at rest" (13.9 %) was the ramp."""
    from qlqg.studies.sampled import rest_state

    data = _data("qlqg")
    data["encoder_counts"] = 1024
    data["cases"] += [dict(copy.deepcopy(c), encoder=True) for c in data["cases"]]
    for c in data["cases"]:
        c["rest"] = {"at_rest": False, "load_span": 0.0, "torque_drift": 0.528, "torque_scatter": 1e-4,
                     "ripple": math.nan, "window_s": [2.0, 3.0]}
        c["ripple"] = 0.139                                        # the number an older study wrote
    text = _text(data)
    for row in _case_rows(text):
        assert "| not at rest: u drifts by 52.8 % of T_c/N_G |" in row, row
    assert "13.9" not in text
    enc = next(ln for ln in text.splitlines() if "encoder of 1024 counts" in ln)
    assert "no ripple at rest: the loop is not at rest over the last second" in enc and "13.9" not in enc, enc
    # the study's criterion on the robot's numbers: u ramps by 0.022 N.m over the window, the load holds
    import numpy as np
    TS, hold, r = 1e-3, 5.0 / 120.0, math.radians(0.5)
    u = np.linspace(-0.027, -0.005, 3000)
    y = np.full(3001, 0.9714 * r)
    rest = rest_state(y, u, r, TS, hold)
    span = (u[-1] - u[2000]) / hold                       # the ramp's change over the window's samples
    assert not rest["at_rest"] and math.isnan(rest["ripple"])
    assert rest["torque_drift"] == pytest.approx(span, rel=1e-9) and rest["load_span"] == 0.0
    # a torque toggling between two values around a constant (a count's edge) is a ripple at rest
    toggle = -0.01 + 0.002 * (-1.0) ** np.arange(3000)
    still = rest_state(y, toggle, r, TS, hold)
    assert still["at_rest"] and still["ripple"] == pytest.approx(0.002 / hold, rel=1e-9)
    # a load creeping by 3 % of the step over the window is not at rest, whatever u does
    creep = rest_state(np.concatenate([y[:2000], y[2000] + np.linspace(0.0, 0.03 * r, 1001)]), toggle, r, TS, hold)
    assert not creep["at_rest"] and creep["load_span"] == pytest.approx(0.03, rel=1e-9)


def test_an_integral_design_names_its_compensators_so_everywhere():
    import matplotlib.pyplot as plt

    from qlqg.report.sampled import sampled_axes

    data = _data("qlqg")
    data["integral"] = True
    text = _text(data)
    assert "### 8.1 QLQG/LTR + integral" in text
    assert "* QLQG/LTR + integral, delay at 500 Hz:" in text
    assert not re.search(r"QLQG/LTR(?! \+ integral)", text), re.findall(r".{30}QLQG/LTR(?! \+ integral).{30}", text)
    fig, axes = sampled_axes(data)
    try:
        labels = [t.get_text() for t in axes[0, 0].get_legend().get_texts()]
        assert labels and all(t.startswith("QLQG/LTR + integral") for t in labels), labels
    finally:
        plt.close(fig)


def test_units_go_on_numbers_and_a_segment_passed_through_is_named_beside_every_stable():
    """ "settling not settled s -> not settled s"; "Every case is stable in the linearization" next to
    "the continuous loop itself is unstable (+32 1/s)" for a table segment."""
    from qlqg.report.sampled import delay_cost, radius_verdict

    data = _data("qlqg")
    for c in data["cases"]:
        c["metrics"]["50"]["settling_time_s"] = math.nan
    line = delay_cost(data, "qlqg")
    assert "settling not settled -> not settled," in line and "not settled s" not in line, line
    data["cases"][-1]["metrics"]["50"]["settling_time_s"] = 0.318
    assert "settling not settled -> 0.318 s," in delay_cost(data, "qlqg")
    data["regimes"]["qlqg"].append({"s_c": 17.65, "s_p": 0.0, "regime": "sliding", "outer": False, "R": None,
                                    "alpha": 32.0, "omega": 0.0, "alpha_rounding": 1e-12, "stability": "unstable",
                                    "where": "while the load slides in the table's segment |v| < 0.00113 rad/s"})
    verdict = _text(data).strip().splitlines()[-1]
    assert verdict.startswith("Every case is stable in the linearization of the regimes the loop can stay in "
                              "(largest spectral radius 0.999 < 1); not in these radii: QLQG/LTR while the load "
                              "slides in the table's segment |v| < 0.00113 rad/s, where the continuous loop is "
                              "unstable (largest real part +32 1/s)"), verdict
    assert radius_verdict(data["cases"]) == "Every case is stable in the linearization (largest spectral radius " \
                                            "0.999 < 1)."
