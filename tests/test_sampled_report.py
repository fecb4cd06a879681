"""Section 8's sentences and figure (report/sampled.py) on constructed study data: every sentence
is a function of the values it speaks of, for the cases that contradicted it (issue 27: no claim
judged, every case diverged, some diverged, a radius within rounding of 1). No build, no run:
the data is :func:`studies.sampled.sampled_study`'s layout, filled by hand."""
from __future__ import annotations

import copy
import math
import re

import pytest

from cosim.metrics import diverged_metrics

AMPS = (0.5, 5.0, 50.0)
RATES = (2000.0, 500.0)
NAMES = {"qlqg": {"settling": "settling time about 0.4 s", "no_overshoot": "no overshoot for any input",
                  "no_sse": "no steady-state error for any constant input",
                  "insensitive": "responses insensitive to the input magnitude"},
         "lqg": {"sse_0.2": "steady-state error of about 0.2 for any constant input",
                 "large_overshoot": "some overshoot for large input",
                 "slow_small": "very slow response for small input"}}


def _metrics(overshoot=0.0, settling=0.4, error=0.001):
    return {"overshoot_pct": overshoot, "settling_time_s": settling, "steady_state_error": error,
            "rise_time_s": 0.2, "settling_time_own_s": settling, "peak": 1.0 + overshoot / 100, "final": 1 - error,
            "status": "ok"}


def _case(kind, rate, delay, *, radius=0.999, rounding=1e-14, diverged=(), keeps=True, claims=None,
          encoder=False, limit=0.1):
    TS = 1.0 / rate
    m = {f"{a:g}": (diverged_metrics() if a in diverged else _metrics()) for a in AMPS}
    return {"controller": kind, "rate_hz": rate, "TS": TS, "delay": delay, "encoder": encoder,
            "status": "diverged" if diverged else "ok", "spectral_radius": radius, "radius_rounding": rounding,
            "continuous_radius": radius, "margin": limit / TS, "friction_gains": {"s_c": 0.0, "s_p": 0.0},
            "metrics": m, "ripple": math.nan if 0.5 in diverged else 1e-12,
            "rest_peak_to_peak": math.nan if 0.5 in diverged else 0.0,
            "claims": claims if claims is not None else {c: True for c in NAMES[kind]}, "keeps": keeps}


def _data(kind="qlqg", *, judged=True, cont_diverged=False, divergent=None, limit=0.1, **case):
    """One compensator's study: the continuous loop (its claims all reproduced, or none), and a case
    per rate and delay built by :func:`_case` with ``case``'s keywords."""
    cont_m = {f"{a:g}": (diverged_metrics() if cont_diverged else _metrics()) for a in AMPS}
    claims = {c: (None if cont_diverged else judged) for c in NAMES[kind]}
    regimes = [{"s_c": 0.0, "s_p": 0.0, "regime": "sliding", "outer": True, "R": None,
                "alpha": -1.5 if divergent is None else divergent, "where": "while the load slides"}]
    return {"rates_hz": list(RATES), "delays": [0, 1], "amplitudes_deg": list(AMPS), "encoder_counts": None,
            "holding_torque": 0.0025, "continuous_step": 1e-4, "claims": {kind: NAMES[kind]},
            "continuous": {kind: {"metrics": cont_m, "claims": claims, "status": "diverged" if cont_diverged else "ok",
                                  "judged": [c for c, v in claims.items() if v]}},
            "regimes": {kind: regimes}, "divergent": {kind: regimes[0] if divergent is not None else None},
            "stability_limit": {kind: {f"delay {d}": {"TS": 0.0 if divergent is not None else limit,
                                                      "friction_gains": {"s_c": 0.0, "s_p": 0.0}} for d in (0, 1)}},
            "cases": [_case(kind, f, d, limit=0.0 if divergent is not None else limit, **case)
                      for d in (0, 1) for f in RATES],
            "largest_TS": {kind: {"delay 0": 2e-3, "delay 1": 2e-3}}}


def _text(data):
    from report.sampled import sampled_lines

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
    data["largest_TS_end"] = {"qlqg": {k: {"TS": 2e-3, "status": "diverged", "lost": []}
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
    from report.sampled import stability_sentence

    data = _data("qlqg", limit=0.0218)
    assert stability_sentence(data, "qlqg").endswith("beyond the grid's longest TS (2 ms).")   # nothing lost
    data["cases"][0]["keeps"] = False
    outside = stability_sentence(data, "qlqg")
    assert "beyond the grid's longest TS (2 ms), so where a claim is lost below" in outside, outside
    inside = stability_sentence(_data("qlqg", limit=1e-3), "qlqg")
    assert "not the cause" not in inside and "inside the grid (its longest TS is 2 ms)" in inside, inside


def test_a_radius_prints_on_its_side_of_1():
    from cosim.stability import format_radius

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

    from report.sampled import sampled_axes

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

    from report.sampled import sampled_axes

    fig, axes = sampled_axes(_data("lqg", cont_diverged=True, diverged=AMPS, keeps=None,
                                   claims={c: None for c in NAMES["lqg"]}, divergent=14.1))
    try:
        labels = [t.get_text() for t in axes[0, 0].get_legend().get_texts()]
        assert "LQG/LTR continuous: diverged" in labels and "LQG/LTR continuous" not in labels, labels
        assert all(math.isfinite(v) for ax in axes.ravel() for v in ax.get_ylim())
    finally:
        plt.close(fig)


def test_keeps_and_the_largest_ts_judge_only_judged_claims_of_runs_that_did_not_diverge():
    from studies.sampled import keeps, largest_ts

    assert keeps({"a": True, "b": False}, []) is None            # nothing judged: nothing kept or lost
    assert keeps({"a": None, "b": None}, ["a"]) is None           # a diverged case: no verdict
    assert keeps({"a": True, "b": False}, ["a"]) is True and keeps({"a": True, "b": False}, ["a", "b"]) is False
    rows = [{"TS": t, "keeps": k} for t, k in ((1e-3, True), (5e-5, True), (2e-3, None), (5e-4, True))]
    assert largest_ts(rows) == (1e-3, rows[2])                    # from the shortest TS up; the diverged one ends it
    assert largest_ts(rows[:2]) == (1e-3, None)
    assert largest_ts([{"TS": 1e-4, "keeps": False}]) == (None, {"TS": 1e-4, "keeps": False})


def test_the_largest_ts_names_what_ended_it():
    from report.sampled import largest_ts_sentence

    data = _data("qlqg")
    data["largest_TS"]["qlqg"] = {"delay 0": 5e-4, "delay 1": None}
    data["largest_TS_end"] = {"qlqg": {"delay 0": {"TS": 2e-3, "status": "ok", "lost": ["no_overshoot"]},
                                       "delay 1": {"TS": 5e-4, "status": "diverged", "lost": []}}}
    assert largest_ts_sentence(data, "qlqg").endswith(
        "no delay: 0.5 ms (2000 Hz) (at 2 ms it loses \"no overshoot for any input\"); "
        "one sample of delay: none of the grid (at 0.5 ms the loop diverged).")
