"""Monte Carlo engine: the built FMUs under a white-noise command, and batch-means statistics.

One run (:func:`run_once`) co-simulates the plant FMU (real stick-slip Coulomb
friction) with a compensator FMU through the project's FMPy master
(:func:`qlqg.cosim.master.simulate`), driven by a command ``r`` that approximates
white noise of intensity ``R``: a zero-order-held Gaussian sequence
``r_k ~ N(0, R / h)`` on the communication grid (its spectrum is ``R`` up to
about ``1/h``). The sequence is drawn from ``numpy.random.default_rng`` seeded
by ``(seed, R)`` (:func:`command_sequence`), so a run is reproducible bit for
bit and runs of different ``R`` are independent.

After a warm-up (discarded, the loop starts at rest) the ``duration`` is cut
into equal batches; per batch the run returns the means of ``x2^2``,
``z2^2``, ``-x2 tau_f`` (the friction torque on the load, so that
``N_eff = E[-x2 tau_f] / E[x2^2]`` is the plant's effective describing gain,
the least-squares gain of the real friction on ``x2``) and ``z2 f(z2)`` (the
compensator's element). :func:`batch_ci` and :func:`summarize` turn batches
of one or more runs (seeds) into estimates with 95 % confidence intervals
(Student t over batch means; a ratio by the delta method), valid when a
batch is long against the loop's correlation times.

FMI side only (numpy and the master); the predictions come from the design
library (:mod:`design.prediction`), the Dask study from :mod:`qlqg.studies.validation`.
"""
from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["RunSpec", "command_sequence", "HeldSequence", "run_once", "batch_ci", "ratio_ci",
           "summarize", "HIST_EDGES"]

#: Histogram edges of x2 in units of the predicted sigma_x2 (x2 = 0 exactly, the
#: stuck load, is counted apart: ``zero_fraction``).
HIST_EDGES = np.linspace(-5.0, 5.0, 81)


def check_grid(duration, warmup, batches, step_size, *, flags=False):
    """Check that a run's times lie on its grid, naming the API arguments or the CLI flags.

    ``duration`` must be a whole multiple (>= 2) of ``batches * step_size`` (equal batches of
    whole steps) and ``warmup`` a whole multiple of ``step_size``.

    Raises
    ------
    ValueError
        Naming each value as ``duration=0.001`` or, with ``flags=True``, as ``--duration 0.001``.
    """
    def name(key, v):
        return f"--{key.replace('_', '-')} {v:g}" if flags else f"{key}={v!r}"

    n = duration / (batches * step_size)
    if abs(n - round(n)) > 1e-6 or round(n) < 2:
        raise ValueError(f"{name('duration', duration)} must be a multiple (>= 2) of "
                         f"{name('batches', batches)} x {name('step_size', step_size)} = "
                         f"{batches * step_size:g} s")
    w = warmup / step_size
    if abs(w - round(w)) > 1e-6:
        raise ValueError(f"{name('warmup', warmup)} must be a multiple of {name('step_size', step_size)}")


@dataclass(frozen=True)
class RunSpec:
    """One Monte Carlo run.

    Attributes
    ----------
    controller : {"qlqg", "lqg"}
    R : float
        Command intensity [rad^2 s].
    seed : int
        Seed of the command sequence (with ``R``).
    duration : float
        Measured time after the warm-up [s]; a multiple of ``batches * step_size``.
    warmup : float
        Discarded time from rest [s]; a multiple of ``step_size``.
    step_size : float
        Communication step h [s].
    batches : int
        Batches of the measured time.
    sigma_ref : float
        Scale of the x2 histogram [rad/s] (the predicted sigma_x2).
    phi : tuple
        The compensator's element: ``("table", x, f)`` (IRIDF table) or
        ``("linear", k)``; used for ``z2 f(z2)``.
    plant : dict
        Plant FMU parameters set before initialization (e.g. ``{"T_c": 0.0}``).
    """

    controller: str
    R: float
    seed: int
    duration: float
    warmup: float
    step_size: float
    batches: int
    sigma_ref: float
    phi: tuple
    plant: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("R", "duration", "step_size", "sigma_ref"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {name}={v!r}")
        if isinstance(self.warmup, bool) or not isinstance(self.warmup, (int, float)) \
                or not math.isfinite(self.warmup) or self.warmup < 0:
            raise ValueError(f"warmup must be a finite number >= 0, got warmup={self.warmup!r}")
        for name in ("seed", "batches"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "batches" else 0):
                raise ValueError(f"{name} must be an integer >= {1 if name == 'batches' else 0}, "
                                 f"got {name}={v!r}")
        if self.controller not in ("qlqg", "lqg"):
            raise ValueError(f"controller must be 'qlqg' or 'lqg', got {self.controller!r}")
        check_grid(self.duration, self.warmup, self.batches, self.step_size)

    @property
    def n_warm(self):
        return int(round(self.warmup / self.step_size))

    @property
    def n_measured(self):
        return int(round(self.duration / self.step_size))

    def key(self):
        """Stable id of the run (hash of every field)."""
        text = repr(sorted((k, _plain(v)) for k, v in asdict(self).items()))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def as_dict(self):
        d = asdict(self)
        d["phi"] = _plain(self.phi)
        return d

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        d["phi"] = tuple(tuple(p) if isinstance(p, list) else p for p in d["phi"])
        return cls(**d)


def _plain(v):
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in sorted(v.items())}
    return v


def _R_key(R):
    """The 64 bits of the float R as an integer (seeds independent streams per R)."""
    return struct.unpack("<Q", struct.pack("<d", float(R)))[0]


def command_sequence(R, seed, n, step_size):
    """``n`` samples ``r_k ~ N(0, R / h)``: white noise of intensity ``R`` held over each step.

    Seeded by ``numpy.random.SeedSequence([seed, bits of R])``.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _R_key(R)]))
    return rng.standard_normal(int(n)) * math.sqrt(float(R) / float(step_size))


class HeldSequence:
    """``r(t) = r_k`` for ``t = k h`` (the master evaluates inputs on its exact grid)."""

    def __init__(self, values, step_size, start_time=0.0):
        self.values = np.asarray(values, dtype=float)
        self.step_size = float(step_size)
        self.start_time = float(start_time)

    def __call__(self, t):
        k = int(round((t - self.start_time) / self.step_size))
        return float(self.values[min(max(k, 0), self.values.size - 1)])


def _phi(phi):
    from controller_fmu.model import OddPiecewiseLinear

    if phi[0] == "table":
        return OddPiecewiseLinear.from_table(np.asarray(phi[1], dtype=float), np.asarray(phi[2], dtype=float))
    if phi[0] == "linear":
        return OddPiecewiseLinear.linear(float(phi[1]))
    raise ValueError(f"phi must be ('table', x, f) or ('linear', k), got {phi!r}")


def run_once(spec, controller_fmu, plant_fmu, *, keep_trace=False):
    """One run: co-simulate and reduce to batch means.

    Parameters
    ----------
    spec : RunSpec
    controller_fmu, plant_fmu : path-like
        The built FMUs.
    keep_trace : bool
        Also return the measured ``x2`` samples (tests).

    Returns
    -------
    dict
        ``m2_x2``, ``m2_z2``, ``a_plant`` (``-x2 tau_f``), ``a_comp`` (``z2 f(z2)``): per-batch
        means (lists); ``zero_fraction`` (share of samples with x2 = 0, the stuck load);
        ``hist`` (counts of the nonzero x2 / sigma_ref on :data:`HIST_EDGES`, with under- and
        overflow at both ends); ``n_samples``; ``digest`` (SHA-256 of the measured x2, z2,
        tau_f bytes); ``simulated_time_s``.

    Raises
    ------
    qlqg.cosim.master.CosimError
        If the co-simulation fails.
    """
    from qlqg.cosim import master

    h = spec.step_size
    n_total = spec.n_warm + spec.n_measured
    r = HeldSequence(command_sequence(spec.R, spec.seed, n_total + 1, h), h)
    res = master.simulate(controller=controller_fmu, plant=plant_fmu, r=r, start_time=0.0,
                          stop_time=n_total * h, step_size=h,
                          parameters={f"Plant.{k}": float(v) for k, v in spec.plant.items()})
    sl = slice(spec.n_warm + 1, n_total + 1)         # samples t_k, k = n_warm+1 ... n_total
    x2 = np.ascontiguousarray(res["Plant.omega_L"][sl])
    tau = np.ascontiguousarray(res["Plant.tau_f"][sl])
    z2 = np.ascontiguousarray(res["Controller.z[2]"][sl])
    if not (np.all(np.isfinite(x2)) and np.all(np.isfinite(z2)) and np.all(np.isfinite(tau))):
        raise FloatingPointError("the co-simulated x2, z2 or tau_f is not finite")
    fz = _phi(spec.phi)(z2)
    B = spec.batches

    def bmeans(v):
        return v.reshape(B, -1).mean(axis=1).tolist()

    nz = x2[x2 != 0.0]
    counts, _ = np.histogram(nz / spec.sigma_ref, bins=HIST_EDGES)
    under = int(np.count_nonzero(nz / spec.sigma_ref < HIST_EDGES[0]))
    over = int(np.count_nonzero(nz / spec.sigma_ref > HIST_EDGES[-1]))
    digest = hashlib.sha256(x2.tobytes() + z2.tobytes() + tau.tobytes()).hexdigest()
    out = {"m2_x2": bmeans(x2 * x2), "m2_z2": bmeans(z2 * z2), "a_plant": bmeans(-x2 * tau),
           "a_comp": bmeans(z2 * fz), "zero_fraction": float(np.mean(x2 == 0.0)),
           "hist": [under, *counts.tolist(), over], "n_samples": int(x2.size), "digest": digest,
           "simulated_time_s": float(n_total * h)}
    if keep_trace:
        out["x2"] = x2
    return out


def _t975(dof):
    from scipy.stats import t
    return float(t.ppf(0.975, dof))


def batch_ci(values):
    """Mean and 95 % CI of the mean of batch means (Student t, ``len - 1`` dof)."""
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        raise ValueError(f"need at least 2 batches for a confidence interval, got {v.size}")
    m = float(v.mean())
    half = _t975(v.size - 1) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return m, (m - half, m + half)


def sigma_ci(m2_batches):
    """Standard deviation ``sqrt(E[v^2])`` and its 95 % CI from batch means of ``v^2``."""
    m, (lo, hi) = batch_ci(m2_batches)
    return math.sqrt(m), (math.sqrt(max(lo, 0.0)), math.sqrt(hi))


def ratio_ci(a_batches, c_batches):
    """``E[a] / E[c]`` and its 95 % CI by the delta method over batch means.

    NaN for the ratio and both bounds where ``E[c]`` is 0 or not finite (e.g. ``c = x2^2`` of a load
    that never moved, or ``z2^2`` of a compensator element whose input stays 0): no ratio exists.
    """
    a = np.asarray(a_batches, dtype=float)
    c = np.asarray(c_batches, dtype=float)
    if a.size != c.size or a.size < 2:
        raise ValueError("need two equal series of at least 2 batches")
    cm = float(c.mean())
    if cm == 0.0 or not math.isfinite(cm):
        return math.nan, (math.nan, math.nan)
    r = float(a.mean()) / cm
    se = float(np.std(a - r * c, ddof=1)) / (math.sqrt(a.size) * abs(cm))
    half = _t975(a.size - 1) * se
    return r, (r - half, r + half)


def summarize(runs):
    """Estimates with 95 % CIs from the runs (seeds) of one point: batches pooled.

    Returns
    -------
    dict
        ``sigma_x2``, ``sigma_z2``, ``describing_gain`` (plant friction, ``E[-x2 tau_f]/E[x2^2]``),
        ``describing_gain_compensator`` (``E[z2 f(z2)]/E[z2^2]``): each ``{"mean", "ci95"}`` (NaN where
        the denominator's mean is 0: :func:`ratio_ci`);
        ``zero_fraction`` (mean over runs), ``hist`` (summed counts), ``batches``.
    """
    runs = list(runs)
    cat = {k: np.concatenate([np.asarray(r[k], dtype=float) for r in runs])
           for k in ("m2_x2", "m2_z2", "a_plant", "a_comp")}
    out = {}
    for name, (m, ci) in (("sigma_x2", sigma_ci(cat["m2_x2"])), ("sigma_z2", sigma_ci(cat["m2_z2"])),
                          ("describing_gain", ratio_ci(cat["a_plant"], cat["m2_x2"])),
                          ("describing_gain_compensator", ratio_ci(cat["a_comp"], cat["m2_z2"]))):
        out[name] = {"mean": m, "ci95": [ci[0], ci[1]]}
    out["zero_fraction"] = float(np.mean([r["zero_fraction"] for r in runs]))
    out["hist"] = np.sum([r["hist"] for r in runs], axis=0).tolist()
    out["batches"] = int(cat["m2_x2"].size)
    return out
