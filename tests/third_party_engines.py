"""Run an SSP in a third-party co-simulation engine (libcosim, ecos): a script, not a test module.

    python tests/third_party_engines.py {libcosim,ecos} SYSTEM.ssp H N OUT.npz [SIGNAL...]

loads ``SYSTEM.ssp`` unmodified, steps it ``N`` times with the fixed step ``H``
and saves ``time`` and the signals (default ``Plant.theta_L``, ``Controller.u``) after every step
(row k holds the values at t = (k + 1) H) to ``OUT.npz``, before the engine is torn down
(then it prints :data:`SAVED` to stderr). The tests run it in a
subprocess: ecos needs ``libtbb.so.12`` (PyPI's ``tbb``) on ``LD_LIBRARY_PATH``,
which must be set before the process starts (:func:`engine_env`), and a crash of
an engine then cannot take the test process down.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

SIGNALS = ("Plant.theta_L", "Controller.u")


def tbb_lib_dir() -> Path:
    """The folder holding PyPI ``tbb``'s ``libtbb.so.12`` (found from the installed files)."""
    from importlib.metadata import files

    for f in files("tbb") or ():
        if f.name.startswith("libtbb.so.12"):
            return Path(f.locate()).resolve().parent
    raise FileNotFoundError("the tbb package does not provide libtbb.so.12")


def engine_env() -> dict:
    """The environment of the engine subprocess (tbb on LD_LIBRARY_PATH)."""
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join(
        p for p in (str(tbb_lib_dir()), env.get("LD_LIBRARY_PATH", "")) if p)
    return env


def run_engine(engine: str, ssp, out, h: float = 1e-3, n: int = 2000, signals=SIGNALS, timeout=300):
    """Run this script in a subprocess (:func:`engine_env`) and return the saved results.

    A crash of the engine's teardown *after* the results were saved (rare, in the
    host's freeing of pythonfmu instances) is reported as a warning naming the exit
    status; any failure before the results are saved fails the caller's test.
    """
    import subprocess
    import warnings

    import numpy as np

    # ecos unpacks every SSP into $TMPDIR/ecos_ssp_<uuid> and leaves it there: beside the results,
    # in the test's own folder, which pytest removes (not 280 folders in /tmp)
    env = dict(engine_env(), TMPDIR=str(Path(out).resolve().parent))
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), engine, str(ssp), repr(float(h)),
                        str(int(n)), str(out), *signals], env=env, capture_output=True,
                       text=True, timeout=timeout)
    saved = f"[third_party_engines] {SAVED}" in p.stderr and Path(out).is_file()
    if p.returncode != 0:
        if not saved:
            raise AssertionError(f"{engine} failed on {ssp} (exit status {p.returncode}): "
                                 f"{p.stdout[-2000:]}{p.stderr[-4000:]}")
        warnings.warn(f"{engine} crashed (exit status {p.returncode}) in its teardown after a "
                      f"complete run of {ssp}; the saved results are used. stderr: {p.stderr[-500:]}")
    return np.load(out)


def run_libcosim(ssp: str, h: float, n: int, signals, save):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    ns = round(h * 1e9)
    ex = CosimExecution.from_ssp_file(ssp_path=ssp, step_size=ns)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = []
    for name in signals:
        comp, var = name.split(".", 1)
        idx = ex.slave_index_from_instance_name(comp)
        vr = [v.reference for v in ex.slave_variables(idx) if v.name.decode() == var]
        refs.append((idx, vr[0]))
    rows = []
    for k in range(n):
        if not ex.step():
            raise RuntimeError(f"libcosim: step {k} failed")
        rows.append([(k + 1) * h] + [obs.last_real_values(i, [vr])[0] for i, vr in refs])
    save(rows)
    del obs, ex
    _mark("freed")


def run_ecos(ssp: str, h: float, n: int, signals, save, parameter_set: str | None = "default"):
    from ecospy.EcosSimulation import EcosSimulation

    ids = [name.replace(".", "::", 1) for name in signals]
    with EcosSimulation(ssp_path=ssp, step_size=h) as sim:
        sim.init(parameter_set=parameter_set)   # ecos applies a binding's parameter set by its name
        rows = []
        for k in range(n):
            sim.step()
            rows.append([(k + 1) * h] + [sim.get_real(i) for i in ids])
        save(rows)
        sim.terminate()
    _mark("freed")


def _mark(text):
    print(f"[third_party_engines] {text}", file=sys.stderr, flush=True)


def main(argv):
    import numpy as np

    engine, ssp, h, n, out = argv[:5]
    signals = tuple(argv[5:]) or SIGNALS
    run = {"libcosim": run_libcosim, "ecos": run_ecos, "ecos-unnamed":
           lambda *a: run_ecos(*a, parameter_set=None)}[engine]

    def save(rows):
        rows = np.array(rows, dtype=float)
        np.savez(out, time=rows[:, 0], **{name: rows[:, i + 1] for i, name in enumerate(signals)})
        _mark(SAVED)

    run(str(Path(ssp).resolve()), float(h), int(n), signals, save)
    return 0


#: Printed once the results are saved, before the engine's teardown.
SAVED = "results saved"

if __name__ == "__main__":
    code = main(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    # Skip the interpreter's own teardown: with pythonfmu FMUs loaded into a C++ host,
    # finalizing CPython crashed the process after a complete run in 1 of 60 ecos runs.
    os._exit(code)
