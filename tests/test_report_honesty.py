"""Issue 27: every sentence of the report computed from the values it speaks of.

Each sentence function of sections 1-3, 6 and 7 is fed the cases its numbers contradicted
(the robot joint, the precision stage and the robot with integral action, main before the
fix): diverged runs (a response growing as exp(14 t), or NaN), a stuck step, a fall that is a
fall, a lag that is not most of an error, ... All data are constructed; nothing here runs a
co-simulation (the designs take about a second each).
"""
from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

import design
from qlqg.cosim.metrics import step_metrics
from qlqg.studies.experiments import Experiment

ROBOT = {"J_m": 4e-4, "B_m": 2e-3, "N_G": 120.0, "K_G": 3e5, "J_L": 6.0, "T_c": 5.0}
T = np.linspace(0.0, 2.0, 2001)              # the co-simulation's grid: h = 1 ms, 2 s


@pytest.fixture(scope="module")
def robot():
    return design.design(design.servo_plant(**ROBOT))


@pytest.fixture(scope="module")
def robot_i():
    return design.design(design.servo_plant(**ROBOT), integral=True, specs=False)


def run(controller, deg, kind="ok", ss=0.0, tau=0.1):
    """A step experiment of a given shape, its metrics from qlqg.cosim.metrics as qlqg.studies.experiments has them.

    ``ok``: y = r (1 - ss) (1 - e^(-t/tau)); ``stuck``: y = 0; ``diverged``: y = r e^(14 t) (the
    stage's LQG/LTR loop, largest real part +14.1 1/s); ``nan``: a run whose y turns NaN.
    """
    r = np.full_like(T, math.radians(deg))
    y = {"ok": lambda: r * (1.0 - ss) * (1.0 - np.exp(-T / tau)), "stuck": lambda: 0.0 * r,
         "diverged": lambda: r * np.exp(14.0 * T),
         "nan": lambda: np.where(T < 1.0, r * (1.0 - np.exp(-T / tau)), np.nan)}[kind]()
    return Experiment(controller, float(deg), T, r, y, 0.0 * r, step_metrics(T, r, y))


def six(lqg="ok", qlqg="ok", **kw):
    return [run(c, a, kind, **kw) for c, kind in (("lqg", lqg), ("qlqg", qlqg)) for a in (0.5, 5.0, 50.0)]


def row(lines, start):
    found = [ln for ln in lines if ln.startswith(f"| {start}")]
    assert len(found) == 1, (start, lines)
    return found[0]


def verdict(line):
    return line.rstrip(" |").rsplit("| ", 1)[1]


def _no_absurd_percentage(text):
    """No number printed as a percentage above 1e4 % (the issue's 8.23e14 %)."""
    for m in re.finditer(r"([-+]?\d[\d.]*(?:e[+-]?\d+)?) ?%", text):
        assert abs(float(m.group(1))) <= 1e4, m.group(0)


# ----------------------------------------------------------------------- item 1: diverged runs
def test_the_diverged_run_is_what_the_report_takes_it_for():
    """The constructed cases are what qlqg.cosim.metrics calls them (the report reads that status)."""
    assert run("lqg", 50, "diverged").diverged and run("lqg", 50, "nan").diverged
    assert not run("lqg", 50).diverged and not run("lqg", 0.5, "stuck").diverged


@pytest.mark.parametrize("kind", ["diverged", "nan"])
def test_no_claim_ratio_or_cell_of_section_2_or_3_comes_from_a_diverged_run(robot, kind):
    from qlqg.report.markdown import render_report

    exps = six(lqg=kind)
    reference = {f"LQG/LTR {a:g} deg": 1.34e13 for a in (0.5, 5, 50)}
    reference.update({f"QLQG/LTR {a:g} deg": 1e-3 for a in (0.5, 5, 50)})
    text = render_report(robot, exps, reference=reference)
    lines = text.splitlines()
    # the top says which runs diverged
    top = text.split("## 0.")[0]
    assert "**Diverged**: section 2: LQG/LTR 0.5, 5 and 50 deg" in top
    # section 2: every cell of a diverged run says so
    for a in ("0.5", "5", "50"):
        cells = [c.strip() for c in row(lines, f"LQG/LTR | {a} deg").split("|")[3:-1]]
        assert cells == ["diverged"] * 5, cells
    # the claims that need a diverged run are not judged, and say which run
    big = row(lines, "LQG/LTR: some overshoot for large input")
    assert verdict(big) == "not judged (LQG/LTR 50 deg diverged)"
    assert verdict(row(lines, "LQG/LTR: very slow response")) == "not judged (LQG/LTR 0.5 and 50 deg diverged)"
    assert verdict(row(lines, "LQG/LTR: a steady-state error")).startswith("not judged (LQG/LTR 0.5, 5 and 50 deg")
    assert verdict(row(lines, "QLQG/LTR keeps the performance")) == "not judged (LQG/LTR 0.5 deg diverged)"
    # section 3: the gap of a diverged run is "diverged", no number
    assert row(lines, "LQG/LTR 50 deg | ").split("|")[2].strip() == "diverged"
    _no_absurd_percentage(text)


def test_a_diverged_qlqg_step_leaves_every_claim_on_it_unjudged(robot):
    from qlqg.report.plant import claims_lines

    exps = six()
    exps[4] = run("qlqg", 5.0, "diverged")
    lines = claims_lines(robot, exps)
    for claim in ("QLQG/LTR: no overshoot", "QLQG/LTR: no steady-state error", "QLQG/LTR: responses insensitive",
                  "QLQG/LTR: settling time"):
        assert verdict(row(lines, claim)) == "not judged (QLQG/LTR 5 deg diverged)", claim
    # the claims that do not need it are judged
    assert verdict(row(lines, "QLQG/LTR keeps the performance")) != "not judged (QLQG/LTR 5 deg diverged)"


def test_the_papers_servo_claims_do_not_judge_a_diverged_run():
    from qlqg.report.markdown import _claims_lines

    d = design.design()
    lines = _claims_lines(six(lqg="diverged"), d)
    for claim in ("LQG/LTR: steady-state error of about 0.2", "LQG/LTR: some overshoot", "LQG/LTR: very slow"):
        assert verdict(row(lines, claim)).startswith("not judged (LQG/LTR"), claim
    band = row(lines, "LQG/LTR | 1 |")                # the dead-band table's measured cell
    assert band.split("|")[5].strip().startswith("diverged, diverged, diverged")
    _no_absurd_percentage("\n".join(lines))


def _loop(kind, deg=5.0, stop=3.0, h=1e-3):
    from qlqg.studies.comparison import LoopResult

    t = h * np.arange(round(stop / h) + 1)
    r = np.full_like(t, math.radians(deg))
    y = r * np.exp(14.0 * t) if kind == "diverged" else r * (1.0 - np.exp(-t / 0.1))
    x2 = np.gradient(y, t)
    return LoopResult(t=t, r=r, y=y, u=0.0 * t, x2=x2)


def test_the_comparisons_runs_carry_their_status():
    """qlqg.studies.comparison's metrics of a run growing as exp(14 t): status diverged, every number NaN."""
    from qlqg.studies.comparison import _disturbance_metrics, _sine_metrics, _step_metrics

    m = _step_metrics(_loop("diverged"), math.radians(5.0))
    assert m["status"] == "diverged" and m["oscillation"] is None
    assert all(math.isnan(v) for k, v in m.items() if k not in ("status", "oscillation"))
    assert _step_metrics(_loop("ok"), math.radians(5.0))["status"] == "ok"
    dm = _disturbance_metrics(_loop("diverged", stop=3.5), 0.04)
    assert dm["status"] == "diverged" and math.isnan(dm["peak_deviation_deg"]) and dm["tau_d_Nm"] == 0.04
    sm = _sine_metrics(_loop("diverged", stop=15.0), math.radians(1.0))
    assert sm["status"] == "diverged" and math.isnan(sm["max_peak_error_deg"])
    assert [r["t_s"] for r in sm["reversals"]] == [2.5, 7.5, 12.5]
    assert all(math.isnan(r["peak_error_deg"]) for r in sm["reversals"])


def _comparison(diverged=("lqg",), integral_steps=None):
    """A section-7 data set (qlqg.studies.comparison's layout) with the controllers in ``diverged`` diverged."""
    from qlqg.studies.comparison import CONTROLLER_LABELS

    nan = math.nan

    def step(key, deg):
        if key in diverged:
            return {k: nan for k in ("steady_state_error_pct", "overshoot_pct", "settling_time_s", "peak_torque_Nm",
                                     "last_second_pct", "reversals_last_s")} | {"status": "diverged"}
        base = (integral_steps or {}).get(deg) if key == "qlqg_integral" else None
        return base or {"steady_state_error_pct": 0.1, "overshoot_pct": 0.0, "settling_time_s": 0.4,
                        "peak_torque_Nm": 0.5, "last_second_pct": 0.1, "reversals_last_s": 0, "status": "ok"}

    def dist(key, tau):
        return ({"tau_d_Nm": tau, "peak_deviation_deg": nan, "final_error_deg": nan, "error_before_deg": nan,
                 "status": "diverged"} if key in diverged else
                {"tau_d_Nm": tau, "peak_deviation_deg": 0.3, "final_error_deg": 0.01, "error_before_deg": 0.01,
                 "status": "ok"})

    def sine(key):
        bad = key in diverged
        return {"reversals": [{"t_s": t, "peak_error_deg": nan if bad else 0.17, "stuck_s": nan if bad else 0.2,
                               **({"prefilter_lag_deg": 0.136} if key == "qlqg_integral" else {})}
                              for t in (2.5, 7.5, 12.5)],
                "max_peak_error_deg": nan if bad else 0.17, "status": "diverged" if bad else "ok"}

    keys = list(CONTROLLER_LABELS)
    degs = ("0.5", "5.0", "50.0")
    return {"controllers": dict(CONTROLLER_LABELS), "plant": dict(ROBOT),
            "steps": {k: {d: step(k, d) for d in degs} for k in keys},
            "disturbance": {k: {"plus": dist(k, 10.0), "minus": dist(k, -10.0)} for k in keys},
            "sine": {k: sine(k) for k in keys},
            "mismatch": {k: {s: {d: {kk: v for kk, v in step(k, d).items()
                                     if kk in ("steady_state_error_pct", "overshoot_pct", "last_second_pct",
                                               "settling_time_s", "status")} for d in degs}
                             for s in ("0.7", "1.3")} for k in keys},
            "integral": {"prefilter_rad_s": 4.528, "zero_rad_s": 7.547},
            "settings": {"h_s": 1e-3, "step_time_s": 3.0,
                         "disturbance": {"deg": 5.0, "tau_d_Nm": 10.0, "t_s": 1.5, "stop_s": 3.5},
                         "sine": {"deg": 1.0, "hz": 0.1, "stop_s": 15.0}, "mismatch": [0.7, 1.3]}}


def test_section_7_says_diverged_in_every_cell_of_a_diverged_run():
    from qlqg.report.comparison import comparison_lines, diverged_runs

    lines = comparison_lines(_comparison())
    text = "\n".join(lines)
    rows = [ln for ln in lines if ln.startswith("| LQG/LTR |")]
    assert len(rows) == 3 + 2 + 1 + 6                  # steps, disturbance, sine, mismatch
    for ln in rows:
        cells = [c.strip() for c in ln.split("|")[1:-1]]
        numbers = [c for c in cells[1:] if re.search(r"\d", c) and not re.fullmatch(r"(x [\d.]+|[\d.]+ deg|"
                                                                                        r"[+-][\d.]+ N\.m)", c)]
        assert not numbers and "diverged" in cells, ln
    assert "nan" not in text
    top = diverged_runs(_comparison())
    assert top == ["section 7: LQG/LTR (steps 0.5, 5 and 50 deg; disturbance +10 N.m and -10 N.m; slow sine; "
                   "T_c x 0.7 at 0.5, 5 and 50 deg; T_c x 1.3 at 0.5, 5 and 50 deg)"]


def test_the_integral_claim_of_section_7_is_not_judged_on_a_diverged_step():
    from qlqg.report.comparison import integral_claim_sentence

    data = _comparison(diverged=("qlqg_integral",))
    text = integral_claim_sentence(data["steps"]["qlqg_integral"], data["steps"]["qlqg"], 3.0)
    assert text.endswith("not judged (QLQG/LTR + integral 0.5, 5 and 50 deg diverged).")
    assert "reproduced" not in text


def test_hunting_is_not_read_off_a_diverged_simulation():
    """7.5 read "no hunting (x1 moves by 2.2e+59 rad); agrees" where the run grew without bound."""
    from qlqg.report.comparison import hunting_cells
    from qlqg.studies.hunting import measure_limit_cycle

    t = np.arange(10001) * 1e-3
    x1 = math.radians(1.0) * np.exp(14.0 * np.minimum(t, 5.0)) * np.cos(57.0 * t)
    data = np.zeros(t.size, dtype=[(f, float) for f in ("time", "r", "x1", "x2", "plant_mode")])
    data["time"], data["r"], data["x1"], data["x2"] = t, math.radians(1.0), x1, np.gradient(x1, t)
    data["plant_mode"] = np.sign(data["x2"])
    m = measure_limit_cycle(data, window=5.0)
    assert m.status == "diverged" and not m.hunting and math.isnan(m.amplitude_x1)
    sim = {"hunting": m.hunting, "status": m.status, "amplitude_x1_rad": m.amplitude_x1}
    pred = {"cycles": [], "reason": "none: every predicted cycle is unstable"}
    _, cell, agree = hunting_cells(pred, sim)
    assert cell == "diverged" and agree.startswith("not judged")
    # a run at rest is still read: no hunting, and the prediction agrees
    data["x1"] = math.radians(1.0)
    data["x2"], data["plant_mode"] = 0.0, 0.0
    m = measure_limit_cycle(data, window=5.0)
    assert m.status == "ok" and not m.hunting
    assert hunting_cells(pred, {"hunting": False, "status": "ok", "amplitude_x1_rad": 0.0})[2] == "agrees"


def _oscillating_step(deg, hz, swing, stuck_every=None, h=1e-3):
    """A 3 s step whose load oscillates about r at ``hz`` with y/r in 1 +- ``swing`` (the stage's
    QLQG/LTR at T_c x 0.7: 0.7 ... 1.3 at 7.5 Hz), never stuck, or stuck ``stuck_every`` samples at
    each crest (a stick-slip cycle)."""
    from qlqg.studies.comparison import LoopResult

    t = h * np.arange(3001)
    a = math.radians(deg)
    phase = 2 * math.pi * hz * t
    y = a * (1.0 + swing * np.sin(phase) * (1.0 - np.exp(-t / 0.05)))
    x2 = a * swing * 2 * math.pi * hz * np.cos(phase)
    if stuck_every:
        crest = np.flatnonzero(np.diff(np.sign(x2)) != 0)
        for i in crest:
            x2[i + 1:i + 1 + stuck_every] = 0.0
    return LoopResult(t=t, r=np.full_like(t, a), y=y, u=0 * t, x2=x2)


def test_the_last_seconds_reversals_are_counted_and_named():
    from qlqg.studies.comparison import last_second_motion

    h = 1e-3
    for hz in (4.34, 7.47):
        res = _oscillating_step(0.5, hz, 0.3)
        last = res.t >= 2.0
        m = last_second_motion(res.t[last], res.x2[last])
        n = m["reversals_last_s"]
        assert abs(n - 2 * hz) <= 1 and m["oscillation"] == "oscillating" and m["stuck_last_s_pct"] == 0.0
        # reversal times on the grid: each within h, so the span between the first and the last within 2 h
        span = (n - 1) / (2 * hz)
        assert abs(m["oscillation_hz"] - hz) <= hz * 2 * h / (span - 2 * h), m
    res = _oscillating_step(0.5, 7.47, 0.3, stuck_every=3)
    last = res.t >= 2.0
    m = last_second_motion(res.t[last], res.x2[last])
    assert m["oscillation"] == "hunting" and 0.0 < m["stuck_last_s_pct"] < 10.0
    rest = last_second_motion(res.t[last], 0.0 * res.t[last])               # stuck throughout: no cycle
    assert rest["reversals_last_s"] == 0 and rest["oscillation"] is None and rest["stuck_last_s_pct"] == 100.0


def test_a_run_that_hunts_has_no_steady_state_error_in_sections_7_1_and_7_4():
    """Stage, 7.4: "QLQG/LTR | x 0.7 | 0.5 deg | +22.835 % | 47.20 % | 31.371 %" while the load
    oscillated between 0.7 and 1.3 r for 3 s: a snapshot of a cycle read as a steady-state error."""
    from qlqg.report.comparison import comparison_lines
    from qlqg.studies.comparison import MISMATCH_KEYS, _step_metrics

    cycling = _step_metrics(_oscillating_step(0.5, 7.47, 0.3), math.radians(0.5))
    hunting = _step_metrics(_oscillating_step(5.0, 7.49, 0.03, stuck_every=1), math.radians(5.0))
    assert cycling["oscillation"] == "oscillating" and hunting["oscillation"] == "hunting"
    data = _comparison(diverged=())
    data["mismatch"]["qlqg"]["0.7"]["0.5"] = {k: cycling[k] for k in MISMATCH_KEYS}
    data["mismatch"]["qlqg"]["0.7"]["5.0"] = {k: hunting[k] for k in MISMATCH_KEYS}
    data["steps"]["lqg"]["50.0"] = cycling
    lines = comparison_lines(data)
    rows = {ln.split("|")[2].strip() + " " + ln.split("|")[3].strip(): [c.strip() for c in ln.split("|")[1:-1]]
            for ln in lines if ln.startswith("| QLQG/LTR | x 0.7 |")}
    osc, hunt = rows["x 0.7 0.5 deg"], rows["x 0.7 5 deg"]
    assert osc[3] == "oscillating" and hunt[3] == "hunting"                    # no steady-state error read
    assert f"{cycling['steady_state_error_pct']:+.3f}" not in " ".join(osc)
    assert osc[6].startswith(f"{cycling['reversals_last_s']}: oscillating at 7.4") and "never stuck" in osc[6]
    assert hunt[6].startswith(f"{hunting['reversals_last_s']}: hunting at 7.") and "stuck" in hunt[6]
    step = [c.strip() for c in row(lines, "LQG/LTR | 50 deg").split("|")[1:-1]]
    assert step[2] == "oscillating" and step[-1].startswith(f"{cycling['reversals_last_s']}: oscillating")
    assert rows["x 0.7 50 deg"][3] == "+0.100 %"                            # a run at rest keeps its number


def test_7_5_says_its_verdict_is_on_its_own_experiment_and_what_7_1s_reversals_are():
    """Undamped gear: 7.5 "no hunting (x1 moves by 2.7e-10 rad in the window); agrees" for LQG/LTR,
    whose 50 deg step in 7.1 reverses 8 times in its last second (a 4.3 Hz oscillation, never stuck)."""
    from qlqg.report.comparison import comparison_lines, limit_cycle_lines

    osc = _step_metrics_of(_oscillating_step(50.0, 4.34, 0.5), 50.0)
    data = _comparison(diverged=())
    data["steps"]["lqg"]["50.0"] = osc
    data["limit_cycle"] = {"settings": {"stop_time_s": 10.0, "window_s": 5.0, "step_deg": 1.0},
                           "lqg": {"predicted": {"hunting": False, "cycles": [], "reason": "none: stable"},
                                   "simulated": {"hunting": False, "status": "ok", "amplitude_x1_rad": 2.7e-10}}}
    text = "\n".join(comparison_lines(data, limit_cycle=limit_cycle_lines(data["limit_cycle"])))
    assert "no hunting after its 1 deg step (x1 moves by 2.7e-10 rad in the window); agrees" in text
    assert "7.5's verdicts are on its own experiment (the 1 deg step for 10 s), not on the runs of 7.1 and 7.4" in text
    assert (f"LQG/LTR 50 deg (7.1): {osc['reversals_last_s']} reversals at {osc['oscillation_hz']:.3g} Hz, the load "
            "never stuck: an oscillation of the loop, not a stick-slip cycle") in text
    assert abs(osc["oscillation_hz"] - 4.34) < 0.05
    quiet = _comparison(diverged=())
    quiet["limit_cycle"] = data["limit_cycle"]
    assert "on its own experiment" not in "\n".join(comparison_lines(quiet, limit_cycle=["x"]))


def _step_metrics_of(res, deg):
    from qlqg.studies.comparison import _step_metrics

    return _step_metrics(res, math.radians(deg))


def test_the_top_of_the_report_names_the_comparisons_diverged_runs(robot):
    from qlqg.report.markdown import diverged_lines

    assert diverged_lines(six(), None) == []
    data = _comparison()
    data["limit_cycle"] = {"lqg": {"simulated": {"status": "diverged"}}}
    (line, _), = [diverged_lines(six(lqg="diverged"), data)]
    assert line.startswith("**Diverged**: section 2: LQG/LTR 0.5, 5 and 50 deg; section 7: LQG/LTR (steps")
    assert "section 7.5's hunting check: LQG/LTR" in line


# ------------------------------------------------------------------------- item 10: stuck steps
def test_a_stuck_step_is_at_rest_not_still_moving(robot):
    """Robot: LQG/LTR at 0.5 deg never moves; the next claim said "not judged (LQG/LTR 0.5 deg still
    moving at 2 s)". A stuck load is at rest, with its error."""
    from qlqg.report.claims import at_rest, not_at_rest_text
    from qlqg.report.plant import claims_lines

    stuck = run("lqg", 0.5, "stuck")
    assert at_rest(stuck) and not_at_rest_text([stuck]) == ""
    exps = [stuck, run("lqg", 5.0, ss=0.25), run("lqg", 50.0, ss=0.007),
            run("qlqg", 0.5, ss=0.4516), run("qlqg", 5.0, ss=-0.0009), run("qlqg", 50.0, ss=-0.0004)]
    keeps = row(claims_lines(robot, exps), "QLQG/LTR keeps the performance")
    assert "moving" not in keeps and "not at rest" not in keeps and "not judged" not in keeps, keeps
    # QLQG/LTR's 45 % is smaller than the stuck LQG/LTR's 100 %, but no kept performance
    assert verdict(keeps).startswith("**no**") and "45.16 %" in keeps
    exps[3] = run("qlqg", 0.5, ss=1e-3)
    assert verdict(row(claims_lines(robot, exps), "QLQG/LTR keeps the performance")) == "yes"
    # and the stuck step's error counts as an error at rest
    assert verdict(row(claims_lines(robot, exps), "LQG/LTR: a steady-state error")).startswith("yes")


def test_a_response_entering_its_band_late_is_not_called_at_rest_at_2_s(robot_i):
    """Robot + integral: "not judged (... still moving at 2 s)" beside "comes to rest after 1.81 s".
    The verdict names what it checked: in its own band only from 1.81 s, after 90 % of the run."""
    from qlqg.report.claims import not_at_rest_text

    late = run("lqg", 0.5, ss=0.03, tau=0.75)         # reaches its own 2 % band at about 1.82 s
    t_own = late.metrics["settling_time_own_s"]
    assert 1.8 < t_own < 2.0, t_own
    text = not_at_rest_text([late], integral=True)
    assert "still moving at 2 s" not in text and f"only from {t_own:.3g} s" in text
    assert text.startswith("not at rest by 1.8 s (90 % of the 2 s run): LQG/LTR + integral 0.5 deg")


def test_the_slow_small_step_verdict_uses_what_is_known_of_a_step_still_moving():
    """A small step not at rest by the end of the run is slower than its own band's entry: "yes"
    where that alone is 1.5 x the large step's, "not judged" where it is not (it was "**no**",
    a verdict on a response still moving)."""
    from qlqg.report.claims import slow_small_row

    small = run("lqg", 0.5, ss=0.03, tau=0.77)         # in its own 2 % band only from about 1.85 s
    big = run("lqg", 50.0, tau=0.35)                   # at rest from about 1.32 s
    t_s, t_b = small.metrics["settling_time_own_s"], big.metrics["settling_time_own_s"]
    assert 1.8 < t_s < 1.5 * t_b, (t_s, t_b)
    line, v = slow_small_row([small, run("lqg", 5.0), big])
    assert v is None and verdict(line).startswith("not judged (the small step not at rest by 1.8 s"), line
    line, v = slow_small_row([small, run("lqg", 5.0), run("lqg", 50.0)])       # large step at rest at 0.4 s
    assert v is True and verdict(line) == "yes" and "a lower bound" in line, line
    # a fast small step is not slow
    line, v = slow_small_row([run("lqg", 0.5), run("lqg", 5.0), run("lqg", 50.0, tau=0.3)])
    assert v is False and verdict(line) == "**no**"


# --------------------------------------------------------------------- item 11: section 6, 7.3
def test_a_fall_to_the_tolerance_floor_is_a_fall():
    """Robot + integral: "ΔG/G does not fall with rho at R = 1e-07 (1.2 % ... 0.0 %)"."""
    from qlqg.report.method import DG_FLOOR, fall_with_rho

    rhos = [1e-5, 1e-6, 1e-7, 1e-8]
    kind, slope = fall_with_rho(rhos, [1.19e-2, 4.33e-3, 1.26e-3, 0.0], DG_FLOOR)
    assert kind == "falls" and 0.3 < slope < 1.0, slope         # through the three values above the floor
    assert fall_with_rho(rhos, [0.0, 0.0, 2.3e-16, 1.1e-17], DG_FLOOR)[0] == "floor"
    assert fall_with_rho(rhos, [1.4e-3, 0.304, 0.288, 0.176], DG_FLOOR)[0] == "rises"    # the robot's R = 1e-5
    assert fall_with_rho(rhos, [0.118, 0.271, 0.237, 0.163], DG_FLOOR)[0] == "rises"


def _psi_rows(rhos, Rs, dG, G0, G1, psi=lambda q, R: 1e-3 * q):
    return [{"rho": q, "R": R, "psi_ratio": psi(q, R), "dG_rel": dG(q, R), "dsigma_rel": -0.01,
             "G_psi0": list(G0(R)), "G_exact": list(G1(R)), "extrapolated": [] if q == rhos[1] else ["rho"]}
            for q in rhos for R in Rs]


def test_the_psi_sentences_follow_their_numbers():
    """Robot + integral: "165 % of that fall comes from neglecting Psi" (G_3 falls by 2.64 with Psi = 0 and
    rises by 1.7 with Psi), "effect on G is not small" where every change is below 1 %."""
    from qlqg.report.method import _psi_lines

    rhos, Rs = [1e-5, 1e-6, 1e-7, 1e-8], [1e-1, 1e-7]
    g0 = lambda R: [92.5, 2.06, 50.3 if R > 1e-3 else 47.7, 0.0164, 1000.0]  # noqa: E731
    g1 = lambda R: [92.5, 2.06, 50.3 if R > 1e-3 else 52.0, 0.0164, 1000.0]  # noqa: E731
    dG = lambda q, R: 0.0 if R > 1e-3 else 1.19e-2 * (q / 1e-5) ** 0.5 * (q > 1e-8)  # noqa: E731
    text = " ".join(_psi_lines(_psi_rows(rhos, Rs, dG, g0, g1), 1e-6))
    assert "does not fall" not in text, text
    assert "165 %" not in text and "comes from neglecting Psi" in text and "rises by 1.7 with Psi" in text
    assert "its effect on G is not small" in text and "G_3's: 47.7 with Psi = 0, 52 exact" in text
    # every change small: the verdict says so
    same = lambda R: g0(R)  # noqa: E731
    text = " ".join(_psi_lines(_psi_rows(rhos, Rs, lambda q, R: 1e-4 * q / 1e-5, g0, same), 1e-6))
    assert "its effect on G is small" in text and "not small" not in text.split("Psi is at most")[1]


def test_the_fall_of_G3_in_words():
    from qlqg.report.method import fall_sentence

    assert "whole fall of G_3" in fall_sentence(1e-1, 1e-7, 50.31, 47.68, 50.31, 52.0)
    text = fall_sentence(1e-1, 1e-6, 6.33, 0.006, 6.52, 0.01)           # the robot: -3 % before
    assert "-3 %" not in text and "understates the fall of G_3 by 3 %" in text, text
    assert "50 % of that fall" in fall_sentence(1e-1, 1e-7, 10.0, 6.0, 10.0, 8.0)


def test_the_monte_carlo_sentence_says_what_its_points_show():
    """Robot: "the prediction degrades with the stuck share, the describing gain first" where the
    point stuck more had the smaller errors and sigma_x2's error was the larger one."""
    from qlqg.report.method import _mc_verdict

    def point(c, zf, eS, eN):
        return {"controller": c, "R": 1e-6, "zero_fraction": zf, "rel_error": {"sigma_x2": eS, "describing_gain": eN},
                "within_ci": {"sigma_x2": False, "describing_gain": False}}

    text = " ".join(_mc_verdict([point("qlqg", 0.897, 92792.402, -1.0), point("lqg", 0.908, 7.228, -0.97)]))
    assert "describing gain first" not in text and "degrades with the stuck share" not in text
    assert "do not grow monotonically with the stuck share" in text and "sigma_x2's is the larger" in text
    assert "heavier tails" not in text
    text = " ".join(_mc_verdict([point("qlqg", 0.2, 0.1, -0.3), point("lqg", 0.5, 0.2, -0.6)]))
    assert "Both errors grow with the stuck share" in text and "the describing gain's is the larger" in text
    # a failed or degenerate prediction gives no number
    text = " ".join(_mc_verdict([point("qlqg", 0.9, None, float("nan"))]))
    assert "n/a" in text and "nan" not in text


def _trade_row(rho, s3, s4, u, ext=True, T=-19.0):
    return {"rho": rho, "extrapolated": ext, "G": [1.0], "crossover_rad_s": 10.0, "S_1_db": -20.5 if s3 else -19.0,
            "spec3_pass": s3, "T_100_db": T, "spec4_pass": s4, "peak_u_Nm": u, "overshoot_pct": 1.0}


def test_the_rho_trade_sentence_does_not_price_spec_3_in_torque_it_does_not_cost():
    """Stage: "Meeting spec 3 costs roll-off and torque: ... the peak torque ... is 0.0 times that of
    rho = 0.01 (2.06e+08 against 7.53e+12 N.m)"."""
    from qlqg.report.method import trade_sentence

    thr = {"spec3_rho_max": 5.2e-3, "spec4_rho_min": 1.4e-3, "lo": 1e-5, "hi": 0.1}
    rows = [_trade_row(0.1, False, True, 6.5), _trade_row(0.01, False, True, 7.5, ext=False, T=-23.3),
            _trade_row(0.001, True, False, 2.0)]
    text = trade_sentence(rows, thr, 0.01)
    assert "costs roll-off (spec 4)." in text and "and torque" not in text and "0.267 times" in text
    assert "with a margin" not in text                   # no uncomputed "no rho meets both with a margin"
    rows[2]["peak_u_Nm"], rows[1]["status"] = float("nan"), "diverged"
    text = trade_sentence(rows, thr, 0.01)
    assert "not judged (the 50 deg step at rho = 0.001 and 0.01 diverged)" in text and "times" not in text
    # bounds not crossed: which side of them the range is on, from the rows
    text = trade_sentence([_trade_row(0.1, False, True, 1.0), _trade_row(0.01, False, True, 2.0, ext=False)],
                          {"spec3_rho_max": None, "spec4_rho_min": None, "lo": 1e-5, "hi": 0.1}, 0.01)
    assert "spec 3 fails at every rho of the table" in text and "spec 4 holds at every rho" in text


def _sine_run(y_of, p=4.528, f=0.1, A=math.radians(1.0), h=1e-3, stuck=None):
    """A 15 s slow-sine run (qlqg.studies.comparison's LoopResult): r = A sin(w t), y = y_of(t, r_f), x2 = 0
    where ``stuck(t)``; r_f the prefilter's exact response (as qlqg.studies.comparison.reversal_errors)."""
    from qlqg.studies.comparison import LoopResult

    w = 2 * math.pi * f
    t = h * np.arange(15001)
    r_f = A * p * (p * np.sin(w * t) - w * np.cos(w * t) + w * np.exp(-p * t)) / (p * p + w * w)
    x2 = np.where(stuck(t), 0.0, 1.0) if stuck is not None else np.ones_like(t)
    return LoopResult(t=t, r=A * np.sin(w * t), y=y_of(t, r_f), u=0 * t, x2=x2), r_f


def test_the_prefilter_lag_is_weighed_against_the_error_at_the_same_instants():
    """Robot with integral action: "lags the sine by up to 0.136 deg ... 79 ... 84 % of its peak error
    there ... so that lag, not friction, is most of its tracking error": the lag's peak (a quarter
    period after the reversal) over the error's (0.9 s after it, once the load has stuck). Constructed
    so: y = r_f less a friction bump 0.9 s after each reversal, the lag's peak 87 % of the error's."""
    from qlqg.report.comparison import prefilter_lag_sentence
    from qlqg.studies.comparison import reversal_errors

    A, p = math.radians(1.0), 4.528
    after = lambda t: np.mod(t - 2.5, 5.0)                                     # noqa: E731
    bump = lambda t: 0.1 * A * np.exp(-0.5 * ((after(t) - 0.9) / 0.1) ** 2)    # noqa: E731
    sign = lambda t: np.where(np.mod(t - 2.5, 10.0) < 5.0, -1.0, 1.0)          # noqa: E731  the lag's sign
    res, r_f = _sine_run(lambda t, r_f: r_f - sign(t) * bump(t), stuck=lambda t: (after(t) > 0.3) & (after(t) < 0.85))
    revs = reversal_errors(res, A, 0.1, prefilter=p)
    for rev in revs:                      # the contradicting case: the old ratio of the peaks says "most"
        assert rev["prefilter_lag_deg"] / rev["peak_error_deg"] > 0.5
        win = (res.t >= rev["t_s"]) & (res.t <= rev["t_s"] + 2.5)
        e, lag = (res.r - res.y)[win], (res.r - r_f)[win]
        i = int(np.argmax(np.abs(e)))
        assert rev["peak_after_s"] == pytest.approx(res.t[win][i] - rev["t_s"], abs=1e-12)
        assert rev["prefilter_lag_at_peak_pct"] == pytest.approx(100 * lag[i] / e[i], rel=1e-9)
        assert rev["prefilter_lag_energy_pct"] == pytest.approx(100 * (1 - np.sum((e - lag) ** 2) / np.sum(e * e)),
                                                                rel=1e-9)
    assert all(r["prefilter_lag_at_peak_pct"] < 50 < r["prefilter_lag_energy_pct"] for r in revs)
    text = prefilter_lag_sentence(p, 0.1, revs)
    assert "not friction, is most" not in text and "most of the error over the quarter period but not of its peak" in text
    assert "at the same instants" in text and "its load is stuck 0.55" in text
    # a pure lag (y = r_f): the lag is the whole error, at its peak and over the window
    res, _ = _sine_run(lambda t, r_f: r_f)
    text = prefilter_lag_sentence(p, 0.1, reversal_errors(res, A, 0.1, prefilter=p))
    assert "that lag, not friction, is most of its tracking error here" in text and " 100 % of the error r - y" in text
    # the stage: a 0.67 deg error stuck 1.8 s, of which the lag is a fifth at the peak and over the window
    stage = [{"t_s": t, "peak_error_deg": 0.672, "peak_after_s": 1.99, "stuck_s": 1.79, "prefilter_lag_deg": 0.136,
              "prefilter_lag_at_peak_pct": 18.3, "prefilter_lag_energy_pct": 42.4} for t in (2.5, 7.5, 12.5)]
    text = prefilter_lag_sentence(p, 0.1, stage)
    assert "the lag is not most of its tracking error here" in text and "stuck 1.79 s" in text
    nan = {k: (math.nan if k != "t_s" else v) for k, v in stage[0].items()}
    assert "not judged" in prefilter_lag_sentence(p, 0.1, [nan] * 3)


def test_the_prefilter_lag_is_that_of_p_over_s_plus_p():
    """reversal_errors' prefilter lag against the steady state of r - r_f = s/(s + p) r for
    r = A sin(w t): A w / sqrt(w^2 + p^2) cos(w t - atan(w/p)), its peak in each window. The
    two differ by the transient, at most A p w e^(-p t_rev)/(p^2 + w^2) in a window from t_rev."""
    from qlqg.studies.comparison import LoopResult, reversal_errors

    p, f, A, h = 4.528, 0.1, math.radians(1.0), 1e-3
    w = 2 * math.pi * f
    t = h * np.arange(15001)
    res = LoopResult(t=t, r=A * np.sin(w * t), y=A * np.sin(w * t), u=0 * t, x2=np.ones_like(t))
    steady = A * w / math.hypot(w, p) * np.cos(w * t - math.atan2(w, p))
    revs = reversal_errors(res, A, f, prefilter=p)
    assert [r["t_s"] for r in revs] == [2.5, 7.5, 12.5]
    for rev in revs:
        win = (t >= rev["t_s"]) & (t <= rev["t_s"] + 0.25 / f)
        tol = A * p * w * math.exp(-p * rev["t_s"]) / (p * p + w * w) + 8 * np.finfo(float).eps * A
        assert abs(math.radians(rev["prefilter_lag_deg"]) - np.max(np.abs(steady[win]))) <= tol, rev
        assert rev["stuck_s"] == 0.0 and rev["peak_error_deg"] == 0.0
        assert math.isnan(rev["prefilter_lag_at_peak_pct"]) and math.isnan(rev["prefilter_lag_energy_pct"])


def test_the_prefilter_is_said_to_remove_the_overshoot_only_where_it_does():
    from qlqg.report.comparison import prefilter_overshoot_sentence

    robot = {d: {"overshoot_pct": v, "status": "ok"} for d, v in (("0.5", 8.88), ("5.0", 8.13), ("50.0", 7.93))}
    assert "so it does not" in prefilter_overshoot_sentence(robot) and "7.93 ... 8.88 %" in prefilter_overshoot_sentence(robot)
    stage = {d: {"overshoot_pct": v, "status": "ok"} for d, v in (("0.5", 0.0), ("5.0", 0.0), ("50.0", 0.01))}
    assert "so it does (" in prefilter_overshoot_sentence(stage)


def test_the_integral_claim_names_every_step_that_misses_the_bar_and_why():
    """Robot with integral action: "(0.5 deg not settled at 3 s)" was the only reason given, while the
    5 deg step (+0.295 %, settled at 1.062 s, then stuck) misses the 0.2 % bar too."""
    from qlqg.report.comparison import integral_claim_sentence

    def step(e, settle, stuck, kind=None, hz=math.nan):
        return {"steady_state_error_pct": e, "settling_time_s": settle, "stuck_last_s_pct": stuck,
                "oscillation": kind, "oscillation_hz": hz, "reversals_last_s": 0 if kind is None else 8,
                "status": "ok"}

    steps = {"0.5": step(2.952, math.nan, 100.0), "5.0": step(0.295, 1.062, 100.0), "50.0": step(0.008, 1.046, 92.3)}
    text = integral_claim_sentence(steps, steps, 3.0)
    tail = text.split("**not reproduced within 3 s, even with integral action**: ", 1)[1]
    assert tail.startswith("0.5 deg (+2.952 %: the load stuck off target through the last second, not settled in the "
                           "2 % band at 3 s) and 5 deg (+0.295 %: settled in the 2 % band at 1.062 s, then the load "
                           "stuck off target through the last second) miss the bar."), tail
    assert "50 deg" not in tail
    # a step that hunts has no steady state: no error is read off it, the cycle is the reason
    steps["50.0"] = step(0.001, 0.5, 2.0, "hunting", 5.62)
    text = integral_claim_sentence(steps, steps, 3.0)
    assert "+0.001 %" not in text and "50 deg (hunting at 5.62 Hz in the last second: no steady state" in text
    assert "with integral action +2.952 %, +0.295 %, hunting at" in text
    steps = {"0.5": step(0.1, 1.3, 100.0), "5.0": step(0.0, 0.9, 100.0)}
    assert integral_claim_sentence(steps, steps, 3.0).endswith("**reproduced by the integral design**.")


def test_the_integral_paragraph_computes_its_ratio_and_the_spread_of_G(robot_i):
    """Section 1 printed "1.35 times" whatever the crossovers, and "G barely moves over R"."""
    from qlqg.report.plant import integral_lines

    d = SimpleNamespace(integral={"zero_rad_s": 7.5, "prefilter_rad_s": 4.5, "base_crossover_rad_s": 10.0},
                        tfl=SimpleNamespace(crossover_rad_s=20.0), options=SimpleNamespace(mu=0.008),
                        operating_points=robot_i.operating_points, G=robot_i.G)
    text = integral_lines(d)[0]
    assert "(2 times the 10 rad/s" in text and "barely" not in text
    Gs = np.array([np.ravel(op.G) for op in robot_i.operating_points])
    worst = float(np.max(np.abs(Gs - np.ravel(robot_i.G)) / np.abs(np.ravel(robot_i.G))))
    assert f"within {100 * worst:.2g} % of every operating point's" in text


# ---------------------------------------------------------------- item 12: recovery, gaps, labels
def test_the_recovery_verdict_follows_the_crossovers():
    from qlqg.report.plant import recovery_sentence

    robot = recovery_sentence(4.236, 11.18, (8.0, 12.5), 0.01)
    assert "**not recovered** at rho = 0.01" in robot and "ratio of 0.379" in robot and "factor 1.25" in robot
    stage = recovery_sentence(9.572, 11.18, (8.0, 12.5), 0.01)
    assert "recovered at rho = 0.01" in stage and "not recovered" not in stage
    assert "**not recovered**" in recovery_sentence(14.5, 11.18, (8.0, 12.5), 0.01)     # above, by more than 1.25


def test_section_1_states_the_recovery_of_this_design(robot):
    from design import analysis as an
    from qlqg.report.plant import design_lines

    p = robot.plant
    wc = an.crossover_frequency(an.loop(p.N(robot.lqg_ltr.linear_gain), p.B, p.C, robot.lqg_ltr.G, robot.H))
    text = "\n".join(design_lines(robot))
    line, = [ln for ln in text.splitlines() if ln.startswith("Loop transfer recovery")]
    ratio = wc / robot.tfl.crossover_rad_s
    assert f"ratio of {ratio:.3g}" in line
    assert ("**not recovered**" in line) == (not 0.8 <= ratio <= 1.25)


def _cosim_and_continuous(h, stop=3.0, k=2.0, p=20.0):
    """The loop P = 1/(s (s + 1)), K = k p/(s + p) (strictly proper, as the FMUs): the step response with
    continuous coupling, and Jacobi-coupled with u and y held over h (both parts stepped exactly)."""
    from scipy.linalg import expm

    # continuous closed loop: x = [y, y', z], z' = -p z + k p (r - y), u = z
    Acl = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 1.0], [-k * p, 0.0, -p]])
    Bcl = np.array([0.0, 0.0, k * p])
    n = round(stop / h)
    M = expm(np.block([[Acl, Bcl[:, None]], [np.zeros((1, 4))]]) * h)
    x, y_c = np.zeros(4), []
    x[3] = 1.0
    for _ in range(n + 1):
        y_c.append(x[0])
        x = M @ x
    # co-simulation: plant [y, y'] with u held, compensator z with y held (exact ZOH maps)
    Mp = expm(np.array([[0, 1, 0], [0, -1, 1], [0, 0, 0]], dtype=float) * h)
    Mc = expm(np.array([[-p, k * p], [0.0, 0.0]]) * h)
    xp, z, y_s = np.zeros(2), 0.0, []
    for _ in range(n + 1):
        y_s.append(xp[0])
        u, y = z, xp[0]
        xp = Mp[:2, :2] @ xp + Mp[:2, 2] * u
        z = Mc[0, 0] * z + Mc[0, 1] * (1.0 - y)
    return np.array(y_c), np.array(y_s)


@pytest.mark.parametrize("h", [1e-3, 1e-2])
def test_the_gap_tolerance_bounds_what_the_hold_makes(h):
    """The tolerance of section 3, read off the co-simulated response, bounds the gap of a Jacobi-coupled
    loop to its continuous coupling, and is of its order (first order in h)."""
    from qlqg.report.markdown import gap_tolerance

    y_c, y_s = _cosim_and_continuous(h)
    gap = float(np.max(np.abs(y_s - y_c)))
    tol = gap_tolerance(y_s, np.ones_like(y_s))
    assert gap <= tol < 10.0 * gap, (gap, tol)


def test_section_3_gives_each_gap_a_tolerance_and_a_verdict(robot):
    from qlqg.report.markdown import gap_tolerance, render_report

    exps = six()
    tol = {f"{'QLQG/LTR' if e.controller == 'qlqg' else 'LQG/LTR'} {e.amplitude_deg:g} deg": gap_tolerance(e.y, e.r)
           for e in exps}
    reference = {k: (0.5 if i == 0 else 2.0) * v for i, (k, v) in enumerate(tol.items())}
    lines = render_report(robot, exps, reference=reference).split("## 3.")[1].splitlines()
    assert row(lines, "experiment").startswith("| experiment | gap [% of the step] | tolerance [% of the step] | within |")
    assert verdict(row(lines, "LQG/LTR 0.5 deg")) == "yes"
    assert verdict(row(lines, "QLQG/LTR 50 deg")) == "**no**"
    assert f"| {100 * tol['QLQG/LTR 50 deg']:.3g} |" in row(lines, "QLQG/LTR 50 deg")


def test_an_integral_designs_compensators_are_labelled_so(robot_i, robot, tmp_path):
    """Robot with integral action: 6.3 co-simulated "the built LQG/LTR compensator FMU", Fig. 6, 8 and 13
    named "LQG/LTR" and "QLQG/LTR", for the integral design's compensators."""
    from qlqg.report import figures as F
    from qlqg.report.markdown import render_report

    exps = six()
    trade = {"studies": {}, "rho_trade": [_trade_row(0.01, True, True, 1.0, ext=False)], "design_rho": 0.01,
             "thresholds": {"spec3_rho_max": None, "spec4_rho_min": None, "lo": 1e-5, "hi": 0.1}}
    text = render_report(robot_i, exps, reference={f"QLQG/LTR {a:g} deg": 1e-3 for a in (0.5, 5, 50)}, method=trade)
    lines = text.splitlines()
    for start in ("QLQG/LTR + integral | 0.5 deg", "LQG/LTR + integral | 50 deg", "QLQG/LTR + integral final G",
                  "LQG/LTR + integral gain G", "QLQG/LTR + integral 5 deg |"):
        row(lines, start)
    assert not [ln for ln in lines if re.match(r"\| Q?LQG/LTR \| [\d.]+ deg", ln)]
    assert "the built LQG/LTR + integral compensator FMU (its tunable G" in text
    assert "the built LQG/LTR compensator FMU (its tunable G" in render_report(robot, exps, method=trade)
    w = np.logspace(-2, 4, 50)
    assert F.fig06(robot_i, tmp_path / "f6.png", w).axes[0].get_title() == \
        "Fig. 6: recovered open-loop TF (LQG/LTR + integral)"
    assert F.fig06(robot, tmp_path / "f6p.png", w).axes[0].get_title() == "Fig. 6: recovered open-loop TF (LQG/LTR)"
    assert F.step_title(robot_i, "lqg") == "Fig. 8: step responses, LQG/LTR + integral (co-simulation)"
    assert F.step_title(robot_i, "qlqg") == "Fig. 13: step responses, QLQG/LTR + integral (co-simulation)"
    assert F.step_title(robot, "qlqg") == "Fig. 13: step responses, QLQG/LTR (co-simulation)"


def test_the_monte_carlo_sentence_counts_what_it_speaks_of():
    """Robot, 6.2: "(P(x2 = 0) >= 1 %, 1 points)", "P(x2 = 0) = 91 ... 91 %" and "sigma_x2's is the
    larger at every point" of a single point."""
    from qlqg.report.method import _mc_verdict

    def point(c, R, zf, eS, eN):
        return {"controller": c, "R": R, "zero_fraction": zf, "rel_error": {"sigma_x2": eS, "describing_gain": eN},
                "within_ci": {"sigma_x2": False, "describing_gain": False}}

    free = [point("qlqg", 1e-1, 0.0, -0.352, 0.6), point("qlqg", 1e-4, 0.005, -0.11, -0.004),
            point("lqg", 1e-1, 0.0, -0.356, 0.6), point("lqg", 1e-4, 0.002, -0.08, -0.05)]
    text = " ".join(_mc_verdict(free + [point("lqg", 1e-6, 0.908, 7.228, -0.97)]))
    assert "(P(x2 = 0) >= 1 %, 1 point)" in text and "(P(x2 = 0) < 1 %, 4 points)" in text
    assert "(P(x2 = 0) = 91 %)" in text and "91 ... 91" not in text
    assert "sigma_x2's is the larger at that point" in text and "at every point" not in text
    text = " ".join(_mc_verdict(free[:1] + [point("lqg", 1e-6, 0.908, 7.228, -0.97),
                                             point("qlqg", 1e-6, 0.897, 9.2, -1.0)]))
    assert "(P(x2 = 0) < 1 %, 1 point)" in text and "2 points)" in text and "P(x2 = 0) = 90 ... 91 %" in text
    assert "sigma_x2's is the larger at every point" in text


def test_the_monte_carlo_points_are_called_what_they_are():
    """6.2 called its R "the design's largest, middle and smallest operating points" whatever they were."""
    from qlqg.report.method import which_points_text

    robot = [1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6]
    assert which_points_text([1e-1, 1e-4, 1e-6], robot) == " (the design's largest, middle and smallest operating points)"
    assert "largest" not in which_points_text([1e-1, 1e-2, 1e-3], robot)
    assert which_points_text([1e-1, 1e-2, 1e-3], robot) == " (3 of the design's 6 operating points)"


def test_a_diverged_rho_trade_step_prices_nothing():
    """The stage's rho-trade rows (overshoots of 8.2e14 %, torques of 7.5e12 N.m): qlqg.studies.rho_trade
    marks such a step diverged with no numbers (tests/test_rho_trade.py); a row so marked, or one
    without a torque, prices nothing."""
    from qlqg.report.method import trade_sentence

    thr = {"spec3_rho_max": 5.2e-3, "spec4_rho_min": 1.4e-3, "lo": 1e-5, "hi": 0.1}
    rows = [_trade_row(0.01, False, True, 7.53e12, ext=False, T=-23.3), _trade_row(0.001, True, False, 2.06e8)]
    rows[0]["status"] = "diverged"
    rows[1]["peak_u_Nm"] = None
    text = trade_sentence(rows, thr, 0.01)
    assert "times" not in text and "N.m" not in text and "diverged" in text, text


def test_section_3_does_not_judge_a_stuck_run():
    # review of issue 27: the tolerance (1 + 2 TV) max|dy| / 2|r| is 0 for a load that never moves, so
    # a stuck run passed (robot: gap 0) or failed (stage: gap 0.00366 %) by chance
    import numpy as np

    from qlqg.report.markdown import _reference_lines
    from qlqg.studies.experiments import Experiment

    t = np.linspace(0, 2, 2001)
    stuck = Experiment("lqg", 0.5, t, np.full_like(t, 0.00873), 1.13e-6 * (1 - np.exp(-t)), 0 * t,
                       {"status": "ok", "steady_state_error": 1.0})
    row = [ln for ln in _reference_lines({"LQG/LTR 0.5 deg": 3.66e-5}, [stuck]) if ln.startswith("| LQG/LTR 0.5")]
    assert row == ["| LQG/LTR 0.5 deg | 0.00366 | - | not judged (stuck: the load never moves, so the hold's "
                   "error has no motion to be read off) |"]


def test_section_2_says_when_the_step_check_finds_the_sampled_loop_unstable():
    # review of issue 27 (an undamped gear): qlqg run co-simulated at h = 1 ms beyond the loop's own
    # stability limit, silently; cosim warned for the same SSPs
    import numpy as np

    from qlqg.report.markdown import step_check_lines
    from qlqg.studies.experiments import Experiment

    t = np.linspace(0, 2, 201)
    msg = "the coupled loop is unstable at h = 0.001 s (...: spectral radius 1 + 5.6e-06 > 1)"
    e = [Experiment(c, a, t, 0 * t + 1, 0 * t + 1, 0 * t, {"status": "ok"},
                    extra={"step_check": {"ok": c == "qlqg", "stable": c == "qlqg", "message": "" if c == "qlqg" else msg}})
         for c in ("lqg", "qlqg") for a in (0.5, 5.0)]
    text = "\n".join(step_check_lines(e))
    assert text.count("**Step check") == 1 and "**Step check, LQG/LTR**: " + msg in text
    assert "calls unstable" in text
    assert step_check_lines(e[2:]) == []
