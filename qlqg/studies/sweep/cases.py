"""Sweep cases: step amplitudes x controllers x Monte Carlo plant variations.

A case is one co-simulation of the built FMUs: a step command of a given
amplitude, one compensator (QLQG/LTR or LQG/LTR) and one set of plant
parameters, set through the plant FMU's parameters. Every case has a stable
``case_id`` (a hash of exactly the inputs that define it), which is what makes
a sweep resumable: a case whose id is already in the result file is skipped.

Plant variations are Monte Carlo samples of ``T_c, J_L, K_G, B_m`` drawn
uniformly within relative bounds around the nominal values,
``p = p_nominal * (1 + b_p * U(-1, 1))``. Sample 0 is the nominal plant.
Sample ``k`` is drawn from its own random stream, seeded by ``(seed, k)``, so
it does not depend on how many samples are requested: growing a sweep from 10
to 100 samples keeps the first 10 (and their finished cases).

Pure Python/NumPy: no FMI, no Dask.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from qlqg.artefacts.names import COMPENSATORS, PLANT_FMU, PLANT_PARAMETERS

#: Relative bounds used when Monte Carlo samples are requested without bounds.
DEFAULT_BOUNDS = {"T_c": 0.2, "J_L": 0.1, "K_G": 0.1, "B_m": 0.2}

#: Controller keys -> (label, FMU file name written by ``qlqg build``): the two compensators of the
#: design (the PID baseline is compared in ``qlqg run``'s report, not swept).
CONTROLLERS = {key: (label, fmu) for key, (label, fmu, _ssp) in COMPENSATORS.items() if key in ("qlqg", "lqg")}


def default_amplitudes_deg(n=20, low=0.5, high=50.0):
    """Step amplitudes log-spaced over the paper's operating range.

    Parameters
    ----------
    n : int
        Number of amplitudes (>= 1).
    low, high : float
        First and last amplitude [deg], ``0 < low <= high``.

    Returns
    -------
    list of float
        ``n`` amplitudes [deg], ascending, from ``low`` to ``high``.
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    low, high = float(low), float(high)
    if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high):
        raise ValueError(f"need 0 < low <= high (finite), got low={low!r}, high={high!r}")
    if n == 1:
        return [low]
    return [float(a) for a in np.logspace(math.log10(low), math.log10(high), int(n))]


def parse_amplitudes(text):
    """Parse a comma-separated list of step amplitudes in degrees, e.g. ``"0.5,5,50"``.

    Raises
    ------
    ValueError
        If an entry is not a finite non-zero number, or the list is empty.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"amplitudes: expected a comma-separated list of degrees, got {text!r}")
    out = []
    for item in text.split(","):
        item = item.strip()
        try:
            value = float(item)
        except ValueError:
            raise ValueError(f"amplitudes: {item!r} is not a number (in {text!r})") from None
        out.append(value)
    return check_amplitudes(out)


def check_amplitudes(amplitudes_deg):
    """Validate step amplitudes [deg]: finite, non-zero, no duplicates; returns a list of float."""
    try:
        values = [float(a) for a in amplitudes_deg]
    except (TypeError, ValueError):
        raise ValueError(f"amplitudes_deg must be a sequence of numbers, got {amplitudes_deg!r}") from None
    if not values:
        raise ValueError("amplitudes_deg is empty")
    for a in values:
        if not math.isfinite(a) or a == 0.0:
            raise ValueError(f"amplitude {a!r} deg is not a finite non-zero number")
    if len(set(values)) != len(values):
        raise ValueError(f"amplitudes_deg has duplicates: {values!r}")
    return values


def parse_bounds(text):
    """Parse relative bounds ``"T_c=0.2,J_L=0.1"`` into a dict; see :func:`check_bounds`."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"bounds: expected NAME=VALUE[,NAME=VALUE...], got {text!r}")
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"bounds: {item.strip()!r} is not NAME=VALUE (in {text!r})")
        if name in out:
            raise ValueError(f"bounds: {name!r} is given twice (in {text!r})")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"bounds: value {value.strip()!r} of {name!r} is not a number") from None
    return check_bounds(out)


def check_bounds(bounds):
    """Validate relative bounds: names in :data:`PLANT_PARAMETERS`, values in [0, 1).

    A bound ``b`` means the parameter is drawn in ``p0 * [1 - b, 1 + b]``;
    ``b < 1`` keeps every physical parameter positive.
    """
    if not isinstance(bounds, Mapping):
        raise ValueError(f"bounds must be a mapping NAME -> relative bound, got {bounds!r}")
    out = {}
    for name, b in bounds.items():
        if name not in PLANT_PARAMETERS:
            raise ValueError(f"bounds: unknown plant parameter {name!r}; "
                             f"choose from {', '.join(PLANT_PARAMETERS)}")
        try:
            b = float(b)
        except (TypeError, ValueError):
            raise ValueError(f"bounds: {name}={b!r} is not a number") from None
        if not (math.isfinite(b) and 0.0 <= b < 1.0):
            raise ValueError(f"bounds: {name}={b!r} must be a relative bound in [0, 1)")
        out[name] = b
    return out


def parse_controllers(text):
    """Parse ``"qlqg,lqg"`` into a tuple of controller keys (see :data:`CONTROLLERS`)."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"controllers: expected a comma-separated list of "
                         f"{', '.join(CONTROLLERS)}, got {text!r}")
    return check_controllers([c.strip() for c in text.split(",")])


def check_controllers(controllers):
    """Validate controller keys; returns a tuple without duplicates, order kept."""
    if isinstance(controllers, str):
        controllers = [controllers]
    out = []
    for c in controllers:
        key = str(c).strip().lower()
        if key not in CONTROLLERS:
            raise ValueError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}")
        if key not in out:
            out.append(key)
    if not out:
        raise ValueError("controllers is empty")
    return tuple(out)


def sample_plants(nominal, bounds, n_samples, seed=0):
    """Monte Carlo plant variations within relative bounds; sample 0 is nominal.

    Parameters
    ----------
    nominal : mapping
        Nominal values of at least the parameters in ``bounds`` (and normally
        all of :data:`PLANT_PARAMETERS`), e.g. the plant FMU's start values.
    bounds : mapping
        Relative bound per parameter, ``0 <= b < 1``; parameters not listed
        stay nominal.
    n_samples : int
        Number of plant samples including the nominal one (>= 1).
    seed : int
        Seed of the random streams; sample ``k`` uses ``numpy.random.default_rng([seed, k])``.

    Returns
    -------
    list of dict
        ``n_samples`` dicts ``{name: value}`` with the keys of ``nominal``.
    """
    if not isinstance(n_samples, (int, np.integer)) or isinstance(n_samples, bool) or n_samples < 1:
        raise ValueError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    bounds = check_bounds(bounds)
    nominal = {str(k): float(v) for k, v in dict(nominal).items()}
    for name, value in nominal.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"nominal {name}={value!r} must be a finite positive number")
    missing = [name for name in bounds if name not in nominal]
    if missing:
        raise ValueError(f"bounds name parameters without a nominal value: {missing}")
    samples = [dict(nominal)]
    # Draw in the fixed order of PLANT_PARAMETERS, one uniform per parameter
    # whether bounded or not, so adding a bound to one parameter does not
    # shift the draws of the others.
    for k in range(1, int(n_samples)):
        rng = np.random.default_rng([int(seed), k])
        u = rng.uniform(-1.0, 1.0, size=len(PLANT_PARAMETERS))
        s = dict(nominal)
        for name, uk in zip(PLANT_PARAMETERS, u):
            if name in bounds:
                s[name] = nominal[name] * (1.0 + bounds[name] * float(uk))
        samples.append(s)
    return samples


@dataclass(frozen=True)
class Case:
    """One co-simulation of a sweep.

    Attributes
    ----------
    controller : str
        Key of :data:`CONTROLLERS` (``"qlqg"`` or ``"lqg"``).
    amplitude_deg : float
        Step amplitude of the command r [deg].
    sample : int
        Index of the plant sample (0 = nominal).
    plant : tuple of (str, float)
        Plant parameters set on the plant FMU, sorted by name.
    stop_time, step_size : float
        Simulated time [s] and communication step h [s].
    fmus : str
        Content hash of the FMUs the case runs (controller and plant); part
        of the id, so a rebuilt FMU makes new cases instead of reusing
        results of the old one.
    design : str
        Hash of the design the controller FMU carries (16 hex digits of the
        SHA-256 of its ``resources/design.json``); recorded in each result row
        so that figures use only the rows of one design.
    case_id : str
        Stable id, see :func:`case_id`.
    """

    controller: str
    amplitude_deg: float
    sample: int
    plant: tuple
    stop_time: float
    step_size: float
    fmus: str = ""
    design: str = field(default="", compare=False)     # implied by fmus; not part of the id
    case_id: str = field(init=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "case_id", case_id(self.controller, self.amplitude_deg,
                                                    dict(self.plant), self.stop_time,
                                                    self.step_size, self.fmus))

    @property
    def parameters(self):
        """Plant parameters as a dict."""
        return dict(self.plant)

    def as_dict(self):
        """Plain-data form (what is sent to a Dask worker)."""
        return {"case_id": self.case_id, "controller": self.controller,
                "amplitude_deg": self.amplitude_deg, "sample": self.sample,
                "plant": dict(self.plant), "stop_time": self.stop_time,
                "step_size": self.step_size, "fmus": self.fmus, "design": self.design}


def case_id(controller, amplitude_deg, plant, stop_time, step_size, fmus=""):
    """Stable id of a case: 16 hex digits of the SHA-256 of its defining inputs.

    Floats enter by ``repr`` (exact round trip), so the same inputs give the
    same id in every process and every Python session; the sample index and
    the seed do not enter, only the parameter values they produced. ``fmus``
    is the content hash of the FMUs the case runs.
    """
    key = {
        "fmus": str(fmus),
        "controller": str(controller),
        "amplitude_deg": repr(float(amplitude_deg)),
        "plant": {k: repr(float(v)) for k, v in sorted(dict(plant).items())},
        "stop_time": repr(float(stop_time)),
        "step_size": repr(float(step_size)),
    }
    text = json.dumps(key, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def make_cases(amplitudes_deg, controllers, plant_samples, stop_time=2.0, step_size=1e-3,
               fmu_hashes=None, design_hashes=None):
    """All cases of a sweep: plant samples x controllers x amplitudes.

    Parameters
    ----------
    amplitudes_deg : sequence of float
        Step amplitudes [deg].
    controllers : sequence of str
        Controller keys (see :data:`CONTROLLERS`).
    plant_samples : sequence of dict
        Plant parameter sets, e.g. from :func:`sample_plants`; index = sample number.
    stop_time : float
        Simulated time per case [s] (> 0).
    step_size : float
        Communication step h [s], ``0 < h <= stop_time``.
    fmu_hashes : mapping, optional
        Controller key -> content hash of the FMUs its cases run (see
        :attr:`Case.fmus`); default: empty hashes.
    design_hashes : mapping, optional
        Controller key -> hash of the design its FMU carries (:attr:`Case.design`).

    Returns
    -------
    list of Case
        Ordered sample-major, then controller, then amplitude, so the nominal
        cases (the amplitude figure) come first.

    Raises
    ------
    ValueError
        On a bad argument, or if two cases would have the same id (e.g. two
        identical plant samples because every bound is 0).
    """
    amplitudes = check_amplitudes(amplitudes_deg)
    ctrls = check_controllers(controllers)
    stop_time, step_size = float(stop_time), float(step_size)
    if not (math.isfinite(stop_time) and stop_time > 0.0):
        raise ValueError(f"stop_time must be a finite number > 0, got {stop_time!r}")
    if not (math.isfinite(step_size) and 0.0 < step_size <= stop_time):
        raise ValueError(f"step_size must satisfy 0 < step_size <= stop_time, got {step_size!r}")
    if isinstance(plant_samples, Mapping) or not isinstance(plant_samples, Sequence) or not plant_samples:
        raise ValueError(f"plant_samples must be a non-empty list of dicts, got {plant_samples!r}")
    fmu_hashes = dict(fmu_hashes or {})
    design_hashes = dict(design_hashes or {})
    cases = []
    for k, plant in enumerate(plant_samples):
        items = tuple(sorted((str(n), float(v)) for n, v in dict(plant).items()))
        for c in ctrls:
            for a in amplitudes:
                cases.append(Case(c, a, k, items, stop_time, step_size,
                                  str(fmu_hashes.get(c, "")), str(design_hashes.get(c, ""))))
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        raise ValueError("two cases are identical (same controller, amplitude and plant "
                         "parameters); with Monte Carlo samples, give non-zero bounds")
    return cases
