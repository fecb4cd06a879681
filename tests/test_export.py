"""design.export / qlqg export: K(s) as control.StateSpace, checked against the FMUs it describes.

The exported StateSpace must have the frequency response of the compensator the FMU
runs: ControllerLQG.fmu (and Controller.fmu inside its first, linear segment) is driven
through FMPy with a sinusoidal y at small amplitude (r = 0), and the steady-state gain
and phase of u are compared with the StateSpace at a few frequencies.
"""
from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

import design
from qlqg.cli import main
from design import analysis as an
from design.export import compensator_ss, export_data

from cosim_support import built

H_STEP = 1e-3                     # the compensator FMUs' default communication step
OMEGAS = (3.0, 30.0, 150.0)       # rad/s: below, near and above the crossover


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return built(tmp_path_factory)


@pytest.fixture(scope="module")
def d(build_dir):
    return design.read_design(build_dir / "design.json")


def test_statespace_is_eq23_with_the_fmu_states(d):
    p = d.plant
    w = np.array([0.1, 1.0, 10.0, 100.0, 1000.0])
    K = compensator_ss(d, "lqg")
    assert K.state_labels == ["z1", "z2", "z3", "z4"] and K.input_labels == ["e"] and K.output_labels == ["u"]
    N = p.N(d.lqg_ltr.linear_gain)
    np.testing.assert_array_equal(K.A, N - p.B @ d.lqg_ltr.G - d.H @ p.C)
    np.testing.assert_array_equal(K.B, -d.H)
    np.testing.assert_array_equal(K.C, -d.lqg_ltr.G)
    # the same transfer as Eq. (23) in design.analysis (input r - y there too)
    ref = an.compensator(N, p.B, p.C, d.lqg_ltr.G, d.H)
    np.testing.assert_allclose(K(1j * w), ref(1j * w), rtol=1e-12)
    for op in d.operating_points:
        Kq = compensator_ss(d, "qlqg", R=op.R)
        ref = an.compensator(p.N(op.gains_compensator), p.B, p.C, d.G, d.H)
        np.testing.assert_allclose(Kq(1j * w), ref(1j * w), rtol=1e-12)
    # sigma: the RIDF of the shipped table at that sigma (the table reproduces N_c within 2 %)
    op = d.operating_points[3]
    Ks = compensator_ss(d, "qlqg", sigma=float(op.statistics.sigma_compensator_inputs[0]))
    Kr = compensator_ss(d, "qlqg", R=op.R)
    assert not np.allclose(Ks.A, compensator_ss(d, "qlqg", N_c=0.0).A)
    np.testing.assert_allclose(Ks(1j * w), Kr(1j * w), rtol=0.02)
    # the closed loop of python-control's negative-feedback convention is stable
    P = control.ss(N, p.B, p.C, 0)
    assert np.all(np.real(control.poles(control.feedback(P * K))) < 0)


@pytest.mark.parametrize("kw, words", [
    ({"controller": "pid"}, ["controller", "pid"]),
    ({"controller": "qlqg"}, ["exactly one of R, sigma or N_c"]),
    ({"controller": "qlqg", "R": 3e-4}, ["R=0.0003", "not an operating point"]),
    ({"controller": "qlqg", "R": 1e-4, "N_c": 1.0}, ["exactly one"]),
    ({"controller": "qlqg", "sigma": -1.0}, ["sigma", "> 0"]),
    ({"controller": "lqg", "R": 1e-4}, ["linear"]),
])
def test_bad_arguments_are_named(d, kw, words):
    with pytest.raises(design.DesignError) as exc:
        compensator_ss(d, **kw)
    for w in words:
        assert w in str(exc.value)


def _fmu_response(fmu_path, name, tmp_path, omega, amplitude):
    """Steady-state complex gain y -> u of a compensator FMU (r = 0), and max |z2| seen."""
    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path), unzipdir=str(tmp_path / name)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        period = 2 * math.pi / omega
        n_warm = round(1.5 / H_STEP)                      # slowest compensator pole ~ -9 1/s
        n_fit = round(math.ceil(0.3 / period) * period / H_STEP)
        t, u, z2 = [], [], 0.0
        for k in range(n_warm + n_fit):
            tk = k * H_STEP
            fmu.setReal([vr["y"], vr["r"]], [amplitude * math.sin(omega * tk), 0.0])
            fmu.doStep(currentCommunicationPoint=tk, communicationStepSize=H_STEP)
            if k + 1 >= n_warm:
                uk, zk = fmu.getReal([vr["u"], vr["z[2]"]])
                t.append((k + 1) * H_STEP)
                u.append(uk)
                z2 = max(z2, abs(zk))
        fmu.terminate()
    finally:
        fmu.freeInstance()
    t = np.array(t)
    M = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(M, np.array(u), rcond=None)
    return complex(a, b) / amplitude, z2


def _check(K_e, fmu, name, tmp_path, amplitude):
    """The FMU's y -> u response equals -K_e (input y - r), exactly for the ZOH-sampled system."""
    K_y = -K_e
    K_d = control.c2d(K_y, H_STEP, "zoh")          # the FMU holds y over each step
    z2_max = 0.0
    for w in OMEGAS:
        g, z2 = _fmu_response(fmu, f"{name}{w:g}", tmp_path, w, amplitude)
        z2_max = max(z2_max, z2)
        gd = complex(K_d(np.exp(1j * w * H_STEP)))
        gc = complex(K_y(1j * w))
        assert abs(g / gd - 1.0) < 1e-4, (w, g, gd)
        # the continuous K(s): gain within 1 %, phase within the hold's delay w h / 2 plus 0.01 rad
        assert abs(abs(g) / abs(gc) - 1.0) < 0.01, (w, abs(g), abs(gc))
        assert abs(np.angle(g / gc)) < w * H_STEP / 2 + 0.01, (w, np.angle(g), np.angle(gc))
    return z2_max


def test_exported_lqg_statespace_is_the_response_of_controllerlqg_fmu(d, build_dir, tmp_path):
    _check(compensator_ss(d, "lqg"), build_dir / "ControllerLQG.fmu", "lqgfr", tmp_path, 1e-3)


def test_exported_qlqg_statespace_is_controller_fmu_inside_its_first_segment(d, build_dir, tmp_path):
    (x, f), = d.nonlinearity
    slope = float(f[1] / x[1])                # the table's linear zone around z2 = 0
    z2_max = _check(compensator_ss(d, "qlqg", N_c=slope), build_dir / "Controller.fmu", "qlqgfr",
                    tmp_path, 1e-6)
    assert z2_max < x[1]                      # the FMU stayed inside that zone


def test_qlqg_export_writes_mat_and_json(d, build_dir, tmp_path, capsys):
    from scipy.io import loadmat

    mat = tmp_path / "k.mat"
    assert main(["export", "--design", str(build_dir / "design.json"), "--format", "mat",
                 "--out", str(mat)]) == 0
    assert "wrote" in capsys.readouterr().out
    m = loadmat(mat, squeeze_me=False, struct_as_record=False)   # MATLAB's shapes, as MATLAB loads them
    lqg, qlqg, table = m["lqg"][0, 0], m["qlqg"][0, 0], m["iridf"][0, 0]
    e = export_data(d)
    for k in ("A", "B", "C", "D", "G"):
        np.testing.assert_array_equal(getattr(lqg, k), e["lqg"][k])
    assert qlqg.A.shape == (4, 4, len(d.operating_points))
    np.testing.assert_array_equal(qlqg.A, e["qlqg"]["A"])
    np.testing.assert_array_equal(qlqg.R, [[op.R] for op in d.operating_points])
    np.testing.assert_array_equal(table.x.ravel(), d.nonlinearity[0][0])
    np.testing.assert_array_equal(table.f.ravel(), d.nonlinearity[0][1])
    np.testing.assert_array_equal(m["H"], d.H)
    assert "u = K(s) (r - y)" in str(m["convention"][0])
    # MATLAB's ss(qlqg.A(:,:,i), qlqg.B(:,:,i), ...) at R(i) is the StateSpace at that operating point
    i = 3
    K = control.ss(*(getattr(qlqg, k)[:, :, i] for k in ("A", "B", "C", "D")))
    w = np.array([1.0, 10.0, 100.0])
    np.testing.assert_allclose(K(1j * w), compensator_ss(d, "qlqg", R=d.operating_points[i].R)(1j * w),
                               rtol=1e-12)

    js = tmp_path / "k.json"
    assert main(["export", "--design", str(build_dir / "design.json"), "--format", "json",
                 "--out", str(js)]) == 0
    j = json.loads(js.read_text())
    assert j["lqg"]["A"] == e["lqg"]["A"].tolist() and j["qlqg"]["G"] == e["qlqg"]["G"].tolist()
    assert [op["R"] for op in j["qlqg"]["operating_points"]] == [op.R for op in d.operating_points]
    assert j["qlqg"]["operating_points"][i]["A"] == e["qlqg"]["A"][..., i].tolist()
    assert j["iridf"][0]["x"] == d.nonlinearity[0][0].tolist()
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def test_qlqg_export_errors(tmp_path, capsys):
    out = tmp_path / "k.mat"
    assert main(["export", "--design", str(tmp_path / "missing.json"), "--format", "mat",
                 "--out", str(out)]) == 1
    assert "missing.json" in capsys.readouterr().err and not out.exists()
    with pytest.raises(SystemExit) as exc:
        main(["export", "--design", "x.json", "--format", "xlsx"])
    assert exc.value.code == 2


def test_export_of_a_linear_plant(tmp_path):
    d0 = design.design(design.servo_plant(T_c=0.0), R=[1e-2, 1e-4])
    e = export_data(d0)
    assert np.all(e["qlqg"]["N_c"] == 0.0) and np.all(e["iridf"][0]["f"] == 0.0)
    # every operating point gives the same compensator (the LQG/LTR design of N = A0)
    np.testing.assert_array_equal(e["qlqg"]["A"][..., 0], e["qlqg"]["A"][..., 1])


@pytest.mark.parametrize("fmt,name", [("mat", "K.json"), ("json", "K.mat"), ("mat", "K")])
def test_qlqg_export_refuses_an_out_of_the_other_format(build_dir, tmp_path, capsys, fmt, name):
    """`--format mat --out K.json` would put a MAT file under a .json name (replacing an earlier
    JSON export): refused, naming both, nothing written."""
    out = tmp_path / name
    out.write_text("an earlier export\n")
    rc = main(["export", "--design", str(build_dir / "design.json"), "--format", fmt, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 1, err
    assert len(err.splitlines()) == 1 and f".{fmt}" in err and str(out) in err, err
    assert out.read_text() == "an earlier export\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_export_rebuilds_the_nonlinear_compensator(tmp_path):
    """``model`` of the export: A0 without the elements, c, e, B, C, G, H and the table rebuild the
    compensator's right-hand side, Eq. (37)-(38), as the FMU's model computes it."""
    import design
    from controller_fmu.model import OddPiecewiseLinear, compensator_from_design
    from design.export import export_data

    d = design.design(specs=False)
    m = export_data(d)["model"]
    x, f = (np.asarray(a) for a in d.nonlinearity[0])
    phi = OddPiecewiseLinear.from_table(x, f)
    comp = compensator_from_design(d.to_dict(), "qlqg")
    rng = np.random.default_rng(0)
    for _ in range(20):
        z, r, y = rng.normal(size=4) * [1e-2, 1.0, 1e-4, 10.0], 0.1 * rng.normal(), 0.1 * rng.normal()
        u = -float(m["G_qlqg"][0] @ z)
        rhs = (m["A0"] @ z - m["output_col"][0] * phi(float(m["input_row"][0] @ z)) + m["B"][:, 0] * u
               + m["H"][:, 0] * (y - float(m["C"][0] @ z) - r))
        ref = comp.derivative(z, r, y)
        assert np.allclose(rhs, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))


# ------------------------------------------------------------------ an integral design (issue 27, item 13)
@pytest.fixture(scope="module")
def d_integral():
    return design.design(integral=True, specs=False)


def test_the_integral_export_states_u_of_r_f_minus_y(d_integral, tmp_path, capsys):
    """The .mat, its equations and `qlqg export --help` said u = K(s) (r - y) for an integral design,
    whose compensator integrates the error to the prefiltered command r_f = p/(s + p) r."""
    from scipy.io import loadmat

    e = export_data(d_integral)
    p = d_integral.integral["prefilter_rad_s"]
    assert "u = K(s) (r_f - y)" in e["convention"] and "r_f = p/(s + p) r" in e["convention"]
    assert not e["convention"].startswith("u = K(s) (r - y)")
    assert "r_f' = p (r - r_f)" in e["model"]["equations"] and "x_e' = y - r_f" in e["model"]["equations"]
    assert e["model"]["prefilter_rad_s"] == p
    np.testing.assert_array_equal(e["prefilter"]["A"], [[-p]])
    np.testing.assert_array_equal(e["prefilter"]["B"], [[p]])
    # the plain design keeps its own convention
    assert export_data(design.design(specs=False))["convention"].startswith("u = K(s) (r - y)")
    # what the user reads: the file, the command's line and its --help
    design.write_design(d_integral, tmp_path / "design.json")
    assert main(["export", "--design", str(tmp_path / "design.json"), "--format", "mat",
                 "--out", str(tmp_path / "k.mat")]) == 0
    assert "u = K(s) (r_f - y)" in capsys.readouterr().out
    m = loadmat(tmp_path / "k.mat", squeeze_me=True, struct_as_record=False)
    assert "u = K(s) (r_f - y)" in str(m["convention"]) and float(m["prefilter"].A) == -p
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    assert "u = K(s) (r_f - y)" in " ".join(capsys.readouterr().out.split())


def test_the_exported_integral_compensator_is_the_model_the_fmu_runs(d_integral):
    """A step of r (y = 0) through the exported prefilter and K(s) against controller_fmu.model's
    compensator of the same design (its LQG/LTR one: linear, so K(s) is exact, not quasi-linear).

    Both are exact solutions for inputs held over h (r is a step, y = 0), so they differ by
    rounding only: per step at most eps times the conditioning of the compensator's modal
    basis (cond(V) of its matrix) in the state, accumulated over the N steps (its pole at 0
    does not damp it): tol = N eps cond(V) max|u|. Fed r - y instead, as the old text said,
    K(s) is far off."""
    from scipy.linalg import expm

    from controller_fmu.model import compensator_from_design

    e = export_data(d_integral)
    A, B, C, _ = (np.asarray(e["lqg"][k], dtype=float) for k in "ABCD")
    Af, Bf, Cf, _ = (np.asarray(e["prefilter"][k], dtype=float) for k in "ABCD")
    n, h, N, r = A.shape[0], 1e-3, 2000, math.radians(1.0)

    def held_step(Ae, Be, Ce):
        """u_k of x' = Ae x + Be r (r held), u = Ce x, exactly (the augmented exponential)."""
        m = Ae.shape[0]
        M = expm(np.block([[Ae, Be], [np.zeros((1, m + 1))]]) * h)
        x, u = np.concatenate([np.zeros(m), [r]]), []
        for _ in range(N):
            x = M @ x
            u.append(float((Ce @ x[:m])[0]))
        return np.array(u)

    # u = K (r_f - y), y = 0: the series of the prefilter and K
    u_export = held_step(np.block([[A, B @ Cf], [np.zeros((1, n)), Af]]), np.vstack([np.zeros((n, 1)), Bf]),
                         np.hstack([C, np.zeros((1, 1))]))
    comp = compensator_from_design(d_integral.to_dict(), "lqg")
    z, u_model = np.zeros(comp.n), []
    for _ in range(N):
        z, u = comp.step(z, r, 0.0, h)
        u_model.append(u)
    u_model = np.array(u_model)
    tol = N * np.finfo(float).eps * np.linalg.cond(np.linalg.eig(comp.M)[1]) * np.max(np.abs(u_model))
    assert np.max(np.abs(u_export - u_model)) <= tol
    u_naive = held_step(A, B, C)                          # u = K (r - y): the prefilter left out
    assert np.max(np.abs(u_naive - u_model)) > 1e3 * tol


def test_the_integral_model_equations_rebuild_its_compensator(d_integral):
    """``model`` of an integral design with INTEGRAL_MODEL_EQUATIONS (x_e' = y - r_f, r_f' = p (r - r_f))
    rebuilds the right-hand side of its compensator's seven states as the FMU's model computes it."""
    from controller_fmu.model import OddPiecewiseLinear, compensator_from_design

    m = export_data(d_integral)["model"]
    x, f = (np.asarray(a) for a in d_integral.nonlinearity[0])
    phi = OddPiecewiseLinear.from_table(x, f)
    comp = compensator_from_design(d_integral.to_dict(), "qlqg")
    p = m["prefilter_rad_s"]
    rng = np.random.default_rng(1)
    for _ in range(20):
        z = rng.normal(size=5) * [1e-2, 1.0, 1e-4, 10.0, 1e-2]
        x_e, r_f, r, y = rng.normal(size=4) * [1e-2, 0.1, 0.1, 0.1]
        u = -float(m["G_qlqg"][0] @ z)
        dz = (m["A0"] @ z - m["output_col"][0] * phi(float(m["input_row"][0] @ z)) + m["B"][:, 0] * u
              + m["H"][:, 0] * (x_e - float(m["C"][0] @ z)))
        rhs = np.concatenate([dz, [y - r_f, p * (r - r_f)]])
        ref = comp.derivative(np.concatenate([z, [x_e, r_f - r]]), r, y)   # its last state as r_f - r
        assert np.allclose(rhs, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))
