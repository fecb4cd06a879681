"""The sampled-data analysis (qlqg.studies.sampled, qlqg.studies.sampled_loop, qlqg.report.sampled): the engine
against the exported C with the native Plant.fmu through FMPy, the radius against qlqg.cosim.stability,
the study's data and its report section, and ``--encoder-counts``.
"""
from __future__ import annotations

import ctypes
import math
import re
import shutil

import numpy as np
import pytest

from cosim_support import built, built_integral, design_dict


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


def _fmpy_loop(step, plant_fmu, deg, n, TS, delay, quantum):
    """The compensator's C step (a ctypes function) with the native Plant.fmu through FMPy: y(t_k)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(plant_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unz = extract(str(plant_fmu))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        state = (ctypes.c_double * 64)()
        r, held, y = math.radians(deg), 0.0, np.zeros(n + 1)
        for k in range(n):
            y[k] = fmu.getReal([vr["theta_L"]])[0]
            ym = quantum * math.floor(y[k] / quantum + 0.5) if quantum else y[k]
            u = step(ctypes.byref(state), r, ym)
            fmu.setReal([vr["u"]], [held if delay else u])
            fmu.doStep(k * TS, TS)
            held = u
        y[n] = fmu.getReal([vr["theta_L"]])[0]
        return y
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(unz, ignore_errors=True)


@pytest.mark.parametrize("delay,counts", [(1, None), (0, None), (0, 1024)])
def test_the_engine_is_the_exported_c_with_the_native_plant_fmu_bit_for_bit(build_dir, delay, counts):
    """The C loop against the same compiled step called from Python with Plant.fmu stepped by FMPy;
    with delay 1 that is tests/test_c_export.py's loop (Jacobi at h = TS)."""
    from plant_fmu.model import SERVO_DEFAULTS
    from qlqg.studies.sampled_loop import compile_compensators, loop_run

    d = design_dict(build_dir)
    TS, n = 1e-3, 400
    lib = compile_compensators([(d, "qlqg", TS), (d, "lqg", TS)])
    par = [dict(SERVO_DEFAULTS, **d["plant"])[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L", "T_c")]
    q = 0.0 if counts is None else 2 * math.pi / counts
    for i, kind in enumerate(("qlqg", "lqg")):
        init, step_addr = lib.functions(i)
        step = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_double, ctypes.c_double)(step_addr)
        ctypes.CFUNCTYPE(None, ctypes.c_void_p)(init)
        for deg in (0.5, 50.0):
            y, u = loop_run(par, (init, step_addr), TS, n, math.radians(deg), delay=delay, quantum=q)
            ref = _fmpy_loop(step, build_dir / "native" / "Plant.fmu", deg, n, TS, delay, q)
            assert np.array_equal(y, ref), (kind, deg, float(np.max(np.abs(y - ref))))
            assert np.max(np.abs(y)) > 0.5 * math.radians(deg)           # it moved: a real step


def test_the_radius_with_delay_is_the_coupled_loops_jacobi_radius(build_dir):
    """With one sample of delay the sampled loop is the master's Jacobi loop (u_{k-1} = -g z_k), so
    its radius is qlqg.cosim.stability's, up to the rounding of two matrix exponentials of the same
    segment: bounded by Bauer-Fike, cond(V) * ||J_ours - J_stability||_2, plus the extra zero
    eigenvalue the held torque's state brings (checked by the radius itself)."""
    from qlqg.artefacts.c_export import SampledCompensator
    from controller_fmu.model import compensator_from_design
    from qlqg.cosim.stability import loop_from_design
    from qlqg.studies.sampled import spectral_radius

    d = design_dict(build_dir)
    for kind in ("qlqg", "lqg"):
        comp = compensator_from_design(d, kind)
        loop = loop_from_design(d, kind)
        for TS in (1e-3, 2e-3):
            sc = SampledCompensator(comp, TS)
            rho1, (s_c, s_p) = spectral_radius(loop, sc, comp.phi.slopes, TS, 1)
            slopes = [float(a) for a in comp.phi.slopes]
            # a segment's exact map of the exported C, or the compensator's map at a describing gain
            Pc, Ge = ((sc.Phi[slopes.index(s_c)], sc.Gamma[slopes.index(s_c)][:, :1]) if s_c in slopes
                      else loop.compensator_map(TS, s_c))
            Pp, Gp = loop.plant_map(TS, s_p)
            ours = np.block([[Pp, -Gp @ sc.g_out.reshape(1, -1)], [Ge @ loop.C, Pc]])
            theirs = loop.discrete(TS, s_c, s_p, "jacobi")
            lam, V = np.linalg.eig(theirs)
            eps = np.finfo(float).eps
            bound = np.linalg.cond(V) * (np.linalg.norm(ours - theirs, 2) + eps * np.linalg.norm(theirs, 2))
            assert abs(rho1 - float(max(abs(lam)))) <= bound, (kind, TS)
            worst = max(loop.spectral_radius(TS, a, b, "jacobi") for a, b in loop.pairs())
            assert abs(rho1 - worst) <= bound + 1e-15 * worst, (kind, TS)
            assert rho1 < 1.0


def test_the_stability_limit_with_delay_is_the_coupled_loops(build_dir):
    """With one sample of delay the limit is qlqg.cosim.stability.largest_stable_step's of the Jacobi loop:
    both bisect to a relative 1e-6, so they agree to 2e-6; the radius crosses 1 there."""
    from qlqg.artefacts.c_export import SampledCompensator
    from controller_fmu.model import compensator_from_design
    from qlqg.cosim.stability import largest_stable_step, loop_from_design
    from qlqg.studies.sampled import spectral_radius, stability_limit

    d = design_dict(build_dir)
    for kind in ("qlqg", "lqg"):
        comp, loop = compensator_from_design(d, kind), loop_from_design(d, kind)
        lim, at = stability_limit(loop, comp, 1)
        ref, ref_at = largest_stable_step(loop, "jacobi", h_max=0.1)
        assert abs(lim - ref) <= 2e-6 * ref and at == ref_at, (kind, lim, ref)
        below = spectral_radius(loop, SampledCompensator(comp, lim), comp.phi.slopes, lim, 1)[0]
        above = spectral_radius(loop, SampledCompensator(comp, lim * (1 + 2e-6)), comp.phi.slopes,
                                lim * (1 + 2e-6), 1)[0]
        assert below < 1.0 <= above, (kind, below, above)


def _judge(build_dir):
    import design

    from qlqg.report.sampled_claims import Section2Claims

    return Section2Claims.of_design(design.read_design(build_dir / "design.json"))


def _run(kind, deg, y_over_r, t):
    from qlqg.cosim.metrics import step_metrics
    from qlqg.studies.experiments import Experiment

    r = math.radians(deg)
    return Experiment(kind, deg, t, np.full(t.size, r), r * y_over_r, np.zeros(t.size), step_metrics(t, r, r * y_over_r))


def test_section_8_judges_by_section_2s_own_rows(build_dir):
    """The stage's LQG/LTR (0.5 deg stuck, 5 deg at rest at +53 %, 50 deg 17 % over, -12 %): section 2
    judged "a steady-state error for constant inputs" yes while section 8, by its own criteria, called
    its "steady-state error of about 0.2" not reproduced. Section 8's claims are section 2's rows,
    whichever table the design gets (the paper's, or a box servo's)."""
    import dataclasses

    import design

    from qlqg.report.markdown import _claims_lines
    from qlqg.report.plant import claims_lines, is_paper_design
    from qlqg.report.sampled import judged_sentence
    from qlqg.report.sampled_claims import Section2Claims, row_verdict

    paper = design.read_design(build_dir / "design.json")
    box = dataclasses.replace(paper, options=dataclasses.replace(paper.options, rho=0.02))
    assert is_paper_design(paper) and not is_paper_design(box)
    t = np.arange(2001) * 1e-3
    rise = 1.0 - np.exp(-t / 0.03)
    runs = [_run("lqg", 0.5, 1.1e-6 * rise, t), _run("lqg", 5.0, 0.466 * rise, t),
            _run("lqg", 50.0, 1.12 * (1.0 - np.exp(-t / 0.05) * np.cos(40.0 * t)), t)]
    for d, table in ((box, lambda e: claims_lines(box, e)), (paper, _claims_lines)):
        ours = Section2Claims.of_design(d)("lqg", runs)
        rows = [row_verdict(ln) for ln in table(runs) if ln.startswith("| LQG/LTR: ")]
        assert [(f"LQG/LTR: {c}", v[0], v[1]) for c, v in ours.items()] == rows, (d.options.rho, ours)
    verdicts = Section2Claims.of_design(box)("lqg", runs)
    assert verdicts["a steady-state error for constant inputs"][0] is True
    assert verdicts["very slow response for small input"][0] is None          # stuck: no response, not a slow one
    assert "steady-state error of about 0.2 for any constant input" in Section2Claims.of_design(paper)("lqg", runs)
    assert Section2Claims.stuck(runs[0]) and not Section2Claims.stuck(runs[1])
    cont = {"status": "ok", "metrics": {f"{e.amplitude_deg:g}": e.metrics for e in runs},
            "claims": {c: v[0] for c, v in verdicts.items()}, "why": {c: v[1] for c, v in verdicts.items()}}
    judged, not_judged = judged_sentence(cont).split("Not reproduced")
    assert "\"a steady-state error for constant inputs\"" in judged and "about 0.2" not in judged
    assert "\"very slow response for small input\": stuck: the small step never moves" in not_judged, not_judged


def test_a_stuck_run_has_no_settling_time_in_the_data(build_dir):
    """The stage's continuous LQG/LTR at 0.5 deg: peak y/r 1.1e-06, yet settling_time_own_s = 0.007."""
    from qlqg.studies.sampled import _judge_runs

    t = np.arange(2001) * 1e-3
    runs = {0.5: _run("lqg", 0.5, 1.1e-6 * (1.0 - np.exp(-t / 0.002)), t),
            50.0: _run("lqg", 50.0, 1.0 - np.exp(-t / 0.05), t)}
    assert math.isfinite(runs[0.5].metrics["settling_time_own_s"])      # step_metrics finds a "settling"
    metrics, verdicts, why = _judge_runs(_judge(build_dir), "lqg", runs)
    assert metrics["0.5"]["stuck"] is True and math.isnan(metrics["0.5"]["settling_time_own_s"])
    assert metrics["50"]["stuck"] is False
    assert metrics["50"]["settling_time_own_s"] == runs[50.0].metrics["settling_time_own_s"]
    assert set(verdicts) == set(why) and verdicts


def test_the_study_its_claims_and_its_report_section(build_dir, tmp_path):
    from qlqg.report.sampled import SAMPLED_FIGURE, sampled_figure, sampled_lines
    from qlqg.studies.sampled import sampled_study

    d = design_dict(build_dir)
    data = sampled_study(d, build_dir, judge=_judge(build_dir), rates_hz=(2000.0, 500.0), encoder_counts=1024)
    assert len(data["cases"]) == 2 * 2 * 2 * 2               # kinds x rates x delays x sensors
    for c in data["cases"]:
        assert 0.0 < c["spectral_radius"] < 1.0 and c["margin"] > 1.0    # stable, and up to a longer TS
        judged = [k for k, v in data["continuous"][c["controller"]]["claims"].items() if v]
        assert c["stability"] == "stable" and c["keeps"] == all(c["claims"][k] for k in judged)
        assert list(c["claims"]) == data["claims"][c["controller"]]
    at_2k = [c for c in data["cases"] if c["rate_hz"] == 2000.0 and not c["encoder"]]
    assert all(c["rest"]["at_rest"] and c["ripple"] <= 1e-3 for c in at_2k)   # <= 0.1 % of T_c / N_G at 2 kHz
    # the paper's QLQG/LTR claims its continuous loop reproduces hold at 2 kHz, with and without delay
    assert data["continuous"]["qlqg"]["claims"]["no overshoot for any input"]
    assert data["claims"]["lqg"] == ["steady-state error of about 0.2 for any constant input",
                                     "some overshoot for large input", "very slow response for small input"]
    assert all(c["keeps"] for c in at_2k if c["controller"] == "qlqg")
    for kind, lt in data["largest_TS"].items():               # the grid: the first case lost ends it
        for key, ts in lt.items():
            rows = sorted((c for c in data["cases"] if c["controller"] == kind
                           and f"delay {c['delay']}" + (" encoder" if c["encoder"] else "") == key),
                          key=lambda c: c["TS"])
            kept = [c["TS"] for c in rows if c["keeps"]]
            assert ts is None or ts in kept and all(c["keeps"] for c in rows if c["TS"] <= ts)
            assert ts is not None or not rows[0]["keeps"]
            end = data["largest_TS_end"][kind][key]                # the first case not kept, or None
            lost = [c for c in rows if not c["keeps"]]
            judged = data["continuous"][kind]["judged"]
            assert end == (None if not lost else {"TS": lost[0]["TS"], "status": lost[0]["status"], "stability": "stable",
                           "lost": [k for k in judged if lost[0]["claims"][k] is False],
                           "not_judged": [k for k in judged if lost[0]["claims"][k] is None],
                           "why": {k: lost[0]["why"][k] for k in judged if lost[0]["claims"][k] is None}})
    fig = sampled_figure(data, tmp_path)
    assert fig.name == SAMPLED_FIGURE and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = "\n".join(sampled_lines(data, fig, tmp_path))
    assert "## 8. The compensator on the drive" in text and f"]({SAMPLED_FIGURE})" in text
    assert "| 2 kHz | 1 | encoder |" in text and "1024 counts" in text
    assert "largest TS of the grid" in text
    worst = max(c["spectral_radius"] for c in data["cases"])
    assert all(c["radius_rounding"] < 1.0 - worst for c in data["cases"])     # judged: far from 1 in rounding
    stable = re.search(r"Every case is stable in the linearization of the regimes the loop can stay in \(largest "
                       r"spectral radius "
                       r"(1 - ([0-9.e+-]+)|[0-9.]+) < 1\)", text)
    assert stable and "1.000000 < 1" not in text, text[-300:]                 # a radius that reads as below 1
    assert eval(stable.group(1)) == pytest.approx(worst, abs=max(1e-6, 0.05 * (1.0 - worst)))
    failed = "\n".join(sampled_lines({"error": "SampledLoopError: zig could not compile"}))
    assert "**This study failed**: SampledLoopError: zig could not compile" in failed


def test_an_integral_design_runs_the_same_way(tmp_path_factory):
    """The integral design's seven-state compensator (its prefilter inside the step) in the same loop:
    its continuous loop reproduces "no steady-state error", and so does the sampled one at 2 kHz."""
    from qlqg.studies.sampled import sampled_study

    b = built_integral(tmp_path_factory)
    data = sampled_study(design_dict(b), b, judge=_judge(b), rates_hz=(2000.0,), kinds=("qlqg",))
    sse = "no steady-state error for any constant input"
    assert data["continuous"]["qlqg"]["claims"][sse]
    assert [c["claims"][sse] and c["keeps"] for c in data["cases"]] == [True, True]   # delay 0, 1
    assert data["largest_TS"]["qlqg"] == {"delay 0": 5e-4, "delay 1": 5e-4}


def test_a_diverging_loop_is_a_result_not_a_failure(build_dir):
    """A user's own LQG/LTR linear gain (300 N.m.s/rad: its continuous loop grows while the load slides)
    diverges: the C loop stops once |y| passes 1e3 rad and leaves NaN, the runs are "diverged" with
    every number NaN, and no claim is judged or kept from them (constructed, not the stage's baseline)."""
    from qlqg.cosim.metrics import DIVERGED
    from plant_fmu.model import SERVO_DEFAULTS
    from qlqg.studies.sampled import _case_runs, _judge_runs, keeps
    from qlqg.studies.sampled_loop import compile_compensators, loop_run

    d = design_dict(build_dir)
    d["lqg_ltr"]["linear_gain"] = 300.0
    TS = 1e-3
    fns = compile_compensators([(d, "lqg", TS)]).functions(0)
    p = dict(SERVO_DEFAULTS, **d["plant"])
    par = [p[k] for k in ("J_m", "B_m", "N_G", "K_G", "J_L", "T_c")]
    r = math.radians(5.0)
    y, u = loop_run(par, fns, TS, 3000, r)
    stop = int(np.argmax(np.isnan(y)))
    assert 0 < stop < 3000 and np.all(np.isnan(y[stop:])) and np.all(np.isnan(u[stop - 1:]))
    assert abs(y[stop - 1]) > 1e3 and np.all(np.abs(y[:stop - 1]) <= 1e3)          # stopped at the bound
    runs, rest = _case_runs(par, fns, TS, 0, 0.0, (0.5, 5.0, 50.0), p["T_c"] / p["N_G"], "lqg")
    metrics, verdicts, why = _judge_runs(_judge(build_dir), "lqg", runs)
    assert all(m["status"] == DIVERGED and m["stuck"] is False for m in metrics.values())
    assert all(math.isnan(v) for m in metrics.values() for k, v in m.items() if k not in ("status", "stuck"))
    assert math.isnan(rest["ripple"]) and math.isnan(rest["rest_peak_to_peak"]) and not rest["at_rest"]
    assert verdicts and all(v is None for v in verdicts.values()) and all("diverged" in w for w in why.values())
    assert keeps(verdicts, ["some overshoot for large input"]) is None


@pytest.mark.parametrize("bad", [3, 0, -8, 4.0, True, "64"])
def test_bad_encoder_counts_are_refused_naming_the_value(bad):
    from qlqg.studies.sampled import check_encoder_counts

    with pytest.raises(ValueError, match=r"an integer >= 4, got " + repr(bad).replace(".", r"\.")):
        check_encoder_counts(bad)


def test_cli_refuses_bad_encoder_counts_before_anything_runs(tmp_path, capsys):
    from qlqg.cli import main

    for bad in ("3", "x4"):
        with pytest.raises(SystemExit) as exc:
            main(["run", "--out", str(tmp_path / "out"), "--encoder-counts", bad])
        assert exc.value.code != 0
        assert f"--encoder-counts: must be an integer >= 4 (counts per load revolution), got {bad!r}" \
               in capsys.readouterr().err
    assert main(["run", "--out", str(tmp_path / "out"), "--encoder-counts", "64", "--skip", "sampled"]) != 0
    assert "--encoder-counts 64 is for the sampled study" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
