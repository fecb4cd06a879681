"""``qlqg bench`` measurements of sweeps at scale: native vs pythonfmu throughput, worker memory.

Registered into :data:`qlqg.bench.command.MEASUREMENTS` when :mod:`qlqg.bench.command` is imported.

- ``sweep.native_vs_python_1_worker``: one LocalCluster of ONE worker process runs,
  side by side in the same run, the default sweep's cases (20 amplitudes x 2
  controllers, 2 s at h = 1 ms) with the pythonfmu FMUs (40 cases) and with the
  native FMUs (200 cases: 5 plant samples, so the native timing is long enough),
  each into a fresh CSV. The untimed warm-up starts the cluster and runs one case
  of each kind (the worker's case process starts, the FMUs are extracted). Reported:
  cases per second (= per core: one worker, one thread, one case process), the
  core-hours a 1,000,000-case study of such cases needs, and native / pythonfmu.
  Target: native >= 8x.
- ``sweep.rss_20000_cases_<kind>``: 20,000 cases run through one worker's case
  process (:func:`qlqg.studies.sweep.sweep._run_batch`, what a Dask task runs, called here
  directly) with the native and with the pythonfmu FMUs. SHORT cases (20 ms
  simulated, 20 steps) keep this minutes long: memory grows per instantiation and
  per case, not per step. Reported: the case process's resident memory after the
  first 500 cases and at the end, and the growth between. Target: <= 50 MB.
"""
from __future__ import annotations

import time
from pathlib import Path

from qlqg.bench.registry import register

#: Targets of the issue.
NATIVE_SPEEDUP_TARGET = 8.0
RSS_GROWTH_TARGET_MB = 50.0
RSS_CASES = 20_000
STUDY_CASES = 1_000_000


def _sweep_rate(bundle, cases, client, out):
    from qlqg.studies.sweep.sweep import run_cases

    t0 = time.perf_counter()
    s = run_cases(bundle, cases, out, client=client, progress=False)
    wall = time.perf_counter() - t0
    return len(cases) / wall, s.n_failed


@register("sweep.native_vs_python_1_worker", max_repeat=1,
          description="default sweep cases (2 s, h = 1 ms) on 1 worker: pythonfmu (40) then native "
                      "(200) in one run; cases/s per core, core-hours per 1e6 cases")
def _native_vs_python():
    from qlqg.bench.bench_cosim import _STATE, _build, _cluster
    from qlqg.studies.sweep.sweep import build_cases, load_fmus

    build = _build()
    _, client = _cluster(1)
    tmp = Path(_STATE["tmp"].name)
    kinds = {}
    for kind, samples in (("python", 1), ("native", 5)):
        bundle = load_fmus(build, ("qlqg", "lqg"), kind)
        kinds[kind] = (bundle, build_cases(bundle, samples=samples))
    if not _STATE.get("native_vs_python_warm"):
        for kind, (bundle, cases) in kinds.items():
            _sweep_rate(bundle, cases[:1], client, tmp / f"warm_{kind}.csv")
        _STATE["native_vs_python_warm"] = True
        return {"note": "warm-up"}
    details = {}
    for kind, (bundle, cases) in kinds.items():
        rate, failed = _sweep_rate(bundle, cases, client, tmp / f"{kind}_{time.monotonic_ns()}.csv")
        details[kind] = {"cases": len(cases), "failed": failed,
                         "cases_per_s_per_core": round(rate, 2),
                         "core_hours_per_1e6_cases": round(STUDY_CASES / rate / 3600.0, 2)}
    speedup = details["native"]["cases_per_s_per_core"] / details["python"]["cases_per_s_per_core"]
    details.update(speedup=round(speedup, 2), target=NATIVE_SPEEDUP_TARGET,
                   meets_target=bool(speedup >= NATIVE_SPEEDUP_TARGET))
    return details


def _rss(kind):
    import numpy as np

    from qlqg.studies.sweep import case_runner
    from qlqg.bench.bench_cosim import _build
    from qlqg.studies.sweep.sweep import _WORKER_RUNNER, _case_dict, _run_batch, build_cases, load_fmus

    from qlqg.bench.bench_cosim import _STATE

    build = _build()
    bundle = load_fmus(build, ("qlqg", "lqg"), kind)
    if not _STATE.get(f"rss_warm_{kind}"):       # the runner's untimed warm-up: not 20,000 again
        _STATE[f"rss_warm_{kind}"] = True
        return {"note": "warm-up"}
    cases = build_cases(bundle, samples=RSS_CASES // 40, stop_time=0.02)    # 20 x 2 x 500
    dicts = [_case_dict(bundle, c) for c in cases]
    _WORKER_RUNNER.pop("runner", None)
    samples, failed = [], 0
    t0 = time.perf_counter()
    try:
        for i in range(0, len(dicts), 500):
            rows = _run_batch(dicts[i:i + 500], bundle)
            failed += sum(r["status"] != "ok" for r in rows)
            samples.append(_WORKER_RUNNER["runner"].rss_bytes / 2**20)
        runner = _WORKER_RUNNER["runner"]
        restarts = runner.started - 1
    finally:
        r = _WORKER_RUNNER.pop("runner", None)
        if r is not None:
            r.close()
    wall = time.perf_counter() - t0
    growth = samples[-1] - samples[0]
    return {"cases": len(dicts), "case_stop_time_s": 0.02, "failed": int(failed),
            "case_process_restarts": int(restarts),
            "rss_after_500_cases_mb": round(samples[0], 1), "rss_end_mb": round(samples[-1], 1),
            "rss_growth_mb": round(growth, 1), "rss_max_mb": round(float(np.max(samples)), 1),
            "cases_per_s": round(len(dicts) / wall, 1),
            "target_mb": RSS_GROWTH_TARGET_MB, "meets_target": bool(growth <= RSS_GROWTH_TARGET_MB),
            "case_timeout_s": case_runner.DEFAULT_TIMEOUT}


for _kind in ("native", "python"):
    register(f"sweep.rss_20000_cases_{_kind}", max_repeat=1,
             description=f"RSS growth of one worker's case process over 20,000 short cases "
                         f"(20 ms simulated each), {_kind} FMUs")(lambda _k=_kind: _rss(_k))
