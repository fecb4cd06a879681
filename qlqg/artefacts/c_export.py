"""The compensator as freestanding C for a drive's control loop at a fixed sample time TS.

``qlqg export --format c --sample-time TS`` writes ``qlqg_compensator.h`` and
``qlqg_compensator.c``: C99 with only ``<stdint.h>``, ``<stddef.h>``, ``<float.h>`` and
``<stdbool.h>``; no libm, no heap, no I/O, no recursion; re-entrant (the caller owns
the ``qlqg_state``); every number of the design is ``const`` data computed here for TS.

The discretization: the exact piecewise-affine flow per table segment, precomputed for
TS. The compensator's nonlinearity (the IRIDF table, or LQG/LTR's linear friction model)
is affine on each segment ``k`` of its input ``v = c . z``, so on it the compensator is
the affine ODE ``z' = M_k z + H_in e + b_k`` (:class:`controller_fmu.model.Compensator`,
``e = y - r``). Its exact zero-order-hold map over TS is ``z+ = Phi_k z + Gamma_k [e, 1]``
(the matrix exponential of the segment's augmented matrix, :class:`plant_fmu.flow.AffineFlow`).
A step takes the segment of ``v`` at the start of the sample and applies its map: the steep
middle segment of a relay-like table (slope 1e4 N.m.s/rad on a user's servo) is integrated
exactly, so nothing chatters, where a held nonlinearity with forward Euler would need
TS < 35 us. The error against the continuous compensator comes only from a segment boundary
crossed inside a sample (the continuous one locates it): it is O(TS) and measured in the
tests. The work per step is constant: every boundary is compared (no early exit), then one
matrix-vector product.

The integral design (:mod:`design.integral`) exports the same way: its state holds the
prefilter's ``r_f``, handled as ``q = r_f - r`` inside the step as the model does.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["PRECISIONS", "SampledCompensator", "sampled_compensator", "c_sources", "write_c"]

PRECISIONS = ("double", "float")
#: The sample times a drive's loop can have [s]: 1 MHz to 10 Hz.
TS_MIN, TS_MAX = 1e-6, 0.1
HEADER = "qlqg_compensator.h"
SOURCE = "qlqg_compensator.c"


class SampledCompensator:
    """The tables of the sampled compensator and its step, in Python (the C's reference).

    Attributes
    ----------
    TS : float
    bounds : (nb,) ndarray
        The segment boundaries of ``v = c . z``.
    c : (n,) ndarray
    Phi : (nb + 1, n, n) ndarray
    Gamma : (nb + 1, n, 2) ndarray
        ``z+ = Phi[k] z + Gamma[k] @ [e, 1]`` on segment ``k``.
    g_out : (n,) ndarray
        ``u = -g_out . z``.
    prefilter : bool
        The last state is the integral design's ``r_f``.
    """

    def __init__(self, comp, TS, u_max=None):
        self.TS = float(TS)
        self.n = comp.n
        self.u_max = None if u_max is None else float(u_max)
        self.bounds = np.array(comp.phi.boundaries, dtype=float)
        self.c = np.array(comp.c_el, dtype=float)
        self.g_out = np.array(comp.g_out, dtype=float)
        self.prefilter = comp.prefilter is not None
        nseg = comp.phi.n_segments
        self.Phi = np.zeros((nseg, self.n, self.n))
        self.Gamma = np.zeros((nseg, self.n, 2))
        for k in range(nseg):
            Phi, Gam = comp._segment(k).flow.transition(self.TS, cache=False)
            self.Phi[k], self.Gamma[k] = Phi, Gam
        if self.u_max is not None:
            # saturated modes (u = +-u_max held over the sample): the observer's model takes the torque
            # the plant gets, and the integral design's integrator holds (anti-windup)
            self.Phi = np.concatenate([self.Phi, np.zeros((2 * nseg, self.n, self.n))])
            self.Gamma = np.concatenate([self.Gamma, np.zeros((2 * nseg, self.n, 2))])
            for m, sign in ((1, 1.0), (2, -1.0)):
                for k in range(nseg):
                    M, g_in = _saturated(comp, k, sign * self.u_max)
                    from plant_fmu.flow import AffineFlow
                    Phi, Gam = AffineFlow(M, g_in).transition(self.TS, cache=False)
                    self.Phi[m * nseg + k], self.Gamma[m * nseg + k] = Phi, Gam
        self.nseg = nseg
        if not (np.all(np.isfinite(self.Phi)) and np.all(np.isfinite(self.Gamma))):
            raise ValueError(f"the compensator's exact map over TS = {TS!r} s overflows; choose a shorter TS")
        self._c, self._g, self._bounds = self.c.tolist(), self.g_out.tolist(), self.bounds.tolist()
        self._Phi, self._Gam = self.Phi.tolist(), self.Gamma.tolist()

    def step(self, z, r, y):
        """One sample: ``(z+, u)`` with ``u = -g_out . z+``: the C's operations in the C's order
        (Python floats are IEEE doubles, so the double C gives the same bits)."""
        z = [float(x) for x in z]
        r, y = float(r), float(y)
        e = y - r
        n = self.n
        if self.prefilter:
            z[-1] -= r
        v = 0.0
        for i in range(n):
            v += self._c[i] * z[i]
        k = sum(1 for b in self._bounds if v > b)
        if self.u_max is not None:                  # the mode of the torque the plant gets now
            ul = 0.0
            for i in range(n):
                ul -= self._g[i] * z[i]
            k += self.nseg * (1 if ul > self.u_max else 2 if ul < -self.u_max else 0)
        Phi, Gam = self._Phi[k], self._Gam[k]
        zn = []
        for i in range(n):
            a = Gam[i][0] * e + Gam[i][1]
            for j in range(n):
                a += Phi[i][j] * z[j]
            zn.append(a)
        if self.prefilter:
            zn[-1] += r
        u = 0.0
        for i in range(n):
            u -= self._g[i] * zn[i]
        if self.u_max is not None:
            u = self.u_max if u > self.u_max else -self.u_max if u < -self.u_max else u
        return np.array(zn), u


def _saturated(comp, k, u_sat):
    """``(M, [h_in, bias])`` of segment ``k`` with the torque held at ``u_sat``: the model's
    ``B u`` is ``B u_sat`` (not ``-B G z``), and an integral design's x_e holds."""
    n = comp.n_model
    a, c = comp.phi.slopes[k], comp.phi.intercepts[k]
    M = np.array(comp.M, dtype=float)
    M[:n, :n] += np.outer(comp.B, comp.G)                 # u no longer -G z
    h_in = np.array(comp.h_in, dtype=float)
    bias = np.zeros(comp.n)
    bias[:n] += comp.B * u_sat
    if comp.prefilter is not None:                        # x_e' = e - q frozen: the integrator holds
        M[n, :] = 0.0
        h_in[n] = 0.0
    M -= a * np.outer(comp.e_el, comp.c_el)
    bias -= c * comp.e_el
    return M, np.column_stack([h_in, bias])


def sampled_compensator(design, kind, TS, u_max=None):
    """:class:`SampledCompensator` of a design (``design.json`` dict) for the sample time TS [s],
    with a torque limit ``u_max`` [N.m] and anti-windup if given."""
    from controller_fmu.model import compensator_from_design

    TS = float(TS)
    if not (math.isfinite(TS) and TS_MIN <= TS <= TS_MAX):
        raise ValueError(f"the sample time must be in [{TS_MIN:g}, {TS_MAX:g}] s (1 MHz to 10 Hz), got {TS!r}")
    if u_max is not None and not (math.isfinite(float(u_max)) and float(u_max) > 0.0):
        raise ValueError(f"the torque limit u_max must be a finite number > 0 [N.m], got {u_max!r}")
    return SampledCompensator(compensator_from_design(design, kind), TS, u_max)


def _lit(x, precision):
    r = repr(float(x))
    if "e" not in r and "." not in r:
        r += ".0"
    return r + ("f" if precision == "float" else "")


def _array(values, precision, indent="    "):
    flat = np.asarray(values, dtype=float)
    if flat.ndim == 1:
        return "{" + ", ".join(_lit(v, precision) for v in flat) + "}"
    return "{\n" + ",\n".join(indent + _array(row, precision, indent + "    ") for row in flat) + "}"


def c_sources(sc, *, precision="double", label=""):
    """``(header, source)`` texts of the exported C (see the module docstring)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return _c_header(sc, precision, label), _c_source(sc, precision)


def _operation_counts(sc):
    """Comparisons, multiplications and additions of one ``qlqg_step`` (constant work)."""
    n, nb = sc.n, sc.bounds.size
    lim = sc.u_max is not None
    return {"compare": nb + (4 if lim else 0), "multiply": n + n * (n + 1) + n + (n if lim else 0),
            "add": 1 + (n - 1) + n * (n + 1) + (n - 1) + (2 if sc.prefilter else 0) + ((n - 1) if lim else 0)}


def _c_header(sc, precision, label):
    """The header: the interface, its usage in a timer interrupt, and the constants' sizes."""
    n, nb = sc.n, sc.bounds.size
    nseg = nb + 1
    lim = sc.u_max is not None
    ops = _operation_counts(sc)
    nmaps = sc.Phi.shape[0]
    limit_text = limit_macro = ""
    if lim:
        limit_text = ("\n * Torque limit QLQG_U_MAX with anti-windup: while the torque of the state is beyond it,"
                      "\n * the step uses the segment's map with u held at the limit, so the observer's model takes"
                      "\n * the torque the motor gets"
                      + (" and the integral design's integrator holds." if sc.prefilter else "."))
        limit_macro = f"\n#define QLQG_U_MAX {_lit(sc.u_max, precision)}"
    header = f"""/* {HEADER}: the compensator {label} as freestanding C99, sampled at
 * QLQG_SAMPLE_TIME, generated by `qlqg export --format c`. Every number is const data of
 * {SOURCE}; no libm, no heap, no I/O, no recursion; re-entrant (the caller owns the state).
 *
 * Discretization: the exact piecewise-affine flow of each segment of the friction model,
 * precomputed for the sample time; the segment is the one of v = c . z at the start of the
 * sample (qlqg/artefacts/c_export.py).{limit_text}
 *
 * Work per step, constant: {ops['compare']} comparisons, {ops['multiply']} multiplications,
 * {ops['add']} additions ({precision}).
 *
 * Usage, in a timer interrupt at 1 / QLQG_SAMPLE_TIME:
 *
 *     static qlqg_state state;               // qlqg_init(&state) once, motor off
 *     static volatile qlqg_real command_rad; // the load angle to go to, set by the application
 *     void control_isr(void)
 *     {{
 *         qlqg_real y = encoder_angle_rad();  // the load angle, sampled now
 *         qlqg_real u = qlqg_step(&state, command_rad, y);
 *         set_motor_torque(u);               // held until the next interrupt
 *     }}
 *
 * The state at rest (qlqg_init) is the loop at rest at its command: enable the drive with
 * command_rad = the load's angle, then move the command. Angles are relative to any zero
 * that both use. Do not compile with -ffast-math: it removes the NaN guard (x == x).
 */
#ifndef QLQG_COMPENSATOR_H
#define QLQG_COMPENSATOR_H

#include <float.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {{
#endif

typedef {precision} qlqg_real;

#define QLQG_SAMPLE_TIME {_lit(sc.TS, precision)}
#define QLQG_N {n}
#define QLQG_SEGMENTS {nseg}
#define QLQG_BOUNDS {nb}
#define QLQG_MAPS {nmaps}{limit_macro}
#define QLQG_OPS_COMPARE {ops['compare']}
#define QLQG_OPS_MULTIPLY {ops['multiply']}
#define QLQG_OPS_ADD {ops['add']}

typedef struct {{
    qlqg_real z[QLQG_N];   /* the compensator's state */
    qlqg_real u;           /* the torque of the last step */
}} qlqg_state;

/* The state at rest: z = 0, u = 0. */
void qlqg_init(qlqg_state *s);
/* One sample: the command r and the measured load angle y [rad] at this sample; returns the
 * motor torque [N.m] to apply over the coming sample period. A non-finite r or y leaves the
 * state as it is and returns the last torque. */
qlqg_real qlqg_step(qlqg_state *s, qlqg_real r, qlqg_real y);

#ifdef __cplusplus
}}
#endif

#endif
"""
    return header


def _c_source(sc, precision):
    """The source: the design's maps as const data and the step over them."""
    nb = sc.bounds.size
    t = "qlqg_real"
    pre = sc.prefilter
    source = f"""/* {SOURCE}: see {HEADER}. Generated; the design's numbers for QLQG_SAMPLE_TIME. */
#include "{HEADER}"

#if QLQG_BOUNDS > 0
static const {t} BOUND[QLQG_BOUNDS] = {_array(sc.bounds if nb else [0.0], precision)};
#endif
static const {t} C_EL[QLQG_N] = {_array(sc.c, precision)};
static const {t} G_OUT[QLQG_N] = {_array(sc.g_out, precision)};
static const {t} PHI[QLQG_MAPS][QLQG_N][QLQG_N] = {_array(sc.Phi, precision)};
static const {t} GAM[QLQG_MAPS][QLQG_N][2] = {_array(sc.Gamma, precision)};

void qlqg_init(qlqg_state *s)
{{
    for (size_t i = 0; i < QLQG_N; i++) s->z[i] = 0;
    s->u = 0;
}}

static bool qlqg_finite(qlqg_real x)   /* not finite(): gcc's GNU modes have a built-in of that name */
{{
    return x == x && x <= {"FLT_MAX" if precision == "float" else "DBL_MAX"} && x >= -{"FLT_MAX" if precision == "float" else "DBL_MAX"};
}}

{t} qlqg_step(qlqg_state *s, {t} r, {t} y)
{{
    if (!qlqg_finite(r) || !qlqg_finite(y)) return s->u;
    {t} e = y - r;
    {t} z[QLQG_N], zn[QLQG_N];
    for (size_t i = 0; i < QLQG_N; i++) z[i] = s->z[i];
{"    z[QLQG_N - 1] -= r;                       /* the prefilter as q = r_f - r */" if pre else ""}
    {t} v = 0;
    for (size_t i = 0; i < QLQG_N; i++) v += C_EL[i] * z[i];
    size_t k = 0;
#if QLQG_BOUNDS > 0
    for (size_t j = 0; j < QLQG_BOUNDS; j++) k += (v > BOUND[j]);   /* every boundary: constant work */
#else
    (void)v;
#endif
#ifdef QLQG_U_MAX
    {t} ul = 0;                                  /* the torque of the state: its mode */
    for (size_t i = 0; i < QLQG_N; i++) ul -= G_OUT[i] * z[i];
    k += QLQG_SEGMENTS * (size_t)(ul > QLQG_U_MAX ? 1 : (ul < -QLQG_U_MAX ? 2 : 0));
#endif
    for (size_t i = 0; i < QLQG_N; i++) {{
        {t} a = GAM[k][i][0] * e + GAM[k][i][1];
        for (size_t j = 0; j < QLQG_N; j++) a += PHI[k][i][j] * z[j];
        zn[i] = a;
    }}
{"    zn[QLQG_N - 1] += r;" if pre else ""}
    {t} u = 0;
    for (size_t i = 0; i < QLQG_N; i++) u -= G_OUT[i] * zn[i];
    if (!qlqg_finite(u)) return s->u;                 /* an overflow changes nothing */
#ifdef QLQG_U_MAX
    u = u > QLQG_U_MAX ? QLQG_U_MAX : (u < -QLQG_U_MAX ? -QLQG_U_MAX : u);
#endif
    for (size_t i = 0; i < QLQG_N; i++) s->z[i] = zn[i];
    s->u = u;
    return u;
}}
"""
    return source


def write_c(design, kind, TS, out_dir, *, precision="double", u_max=None):
    """Write the two files for ``kind`` ("qlqg" or "lqg") of a design dict into ``out_dir``, atomically.

    Returns ``(header_path, source_path)``.
    """
    from design.io import atomic_path

    sc = sampled_compensator(design, kind, TS, u_max)
    label = {"qlqg": "QLQG/LTR", "lqg": "LQG/LTR"}[kind] + (" with integral action" if sc.prefilter else "")
    h, c = c_sources(sc, precision=precision, label=label)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in ((HEADER, h), (SOURCE, c)):
        with atomic_path(out / name, suffix=Path(name).suffix) as tmp:
            tmp.write_text(text, encoding="utf-8")
        paths.append(out / name)
    return tuple(paths)
