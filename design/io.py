"""design.json (schema ``qlqg-design/1``) and plant files.

* :func:`design_to_dict` / :func:`design_from_dict`: a :class:`~design.qlqg.Design`
  and its JSON dictionary; ``design_from_dict(design_to_dict(d)) == d``.
* :func:`write_design` / :func:`read_design`: the file, written atomically
  (a temporary file in the target directory, then :func:`os.replace`), so a
  reader never sees a half-written design.
* :func:`load_plant_file`: a plant file (JSON or TOML) -> plant and options.
* :func:`atomic_path`: the atomic-write step itself, shared by every writer of
  the project (design.json, CSV, JSON, PNG, report, SSP, FMU files).

Layout of design.json (see ``notes/DESIGN_JSON.md``): ``schema``, ``plant``
(physical parameters), ``model`` (A0, B, C, elements), ``filter_gain`` (H,
Eq. (9)), ``tfl`` (L, mu, crossover_rad_s, P), ``lqg_ltr`` (rho, linear_gain,
control_gain), ``qlqg_ltr`` (W, V, operating_points, dropped_operating_points
(R without a fixed point, with the reason; absent in older files), gain_rule, control_gain,
describing_relation, nonlinearity), ``specs`` and ``options``.

For a plant with one element (the servo) the per-element entries are
scalars / one table, as in the contract; with several elements they are
lists with one entry per element.
"""
from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import DesignError
from .iteration import OperatingPoint
from .plant import plant_from_dict
from .qlqg import LQGLTR, Design, DesignOptions
from .specs import SpecBounds
from .statistics import _stats
from .tfl import TFL

__all__ = [
    "SCHEMA",
    "design_to_dict",
    "design_from_dict",
    "write_design",
    "read_design",
    "load_plant_file",
    "atomic_path",
]

SCHEMA = "qlqg-design/1"


def _flat(a):
    return np.asarray(a, dtype=float).reshape(-1).tolist()


def _one_or_list(values, k):
    values = list(values)
    return values[0] if k == 1 else values


def _as_list(value, k, name):
    if k == 1:
        return [value]
    if not isinstance(value, list) or len(value) != k:
        raise DesignError(f"{name} must list {k} entries (one per element), got {value!r}")
    return value


def _point_to_dict(op, n, k):
    st = op.statistics
    sigma = {f"x{i + 1}": float(v) for i, v in enumerate(st.sigma_x)}
    sigma.update({f"z{i + 1}": float(v) for i, v in enumerate(st.sigma_z)})
    sigma["element_inputs"] = {"plant": _flat(st.sigma_plant_inputs),
                               "compensator": _flat(st.sigma_compensator_inputs)}
    return {
        "R": float(op.R),
        "control_gain": _flat(op.G),
        "filter_gain": _flat(op.H),
        "describing_gain": {"plant": _one_or_list(_flat(op.gains_plant), k),
                            "compensator": _one_or_list(_flat(op.gains_compensator), k)},
        "sigma": sigma,
        "iterations": int(op.iterations),
        "residual": float(op.residual),
        "covariance": np.asarray(st.X_t).tolist(),
    }


def design_to_dict(d):
    """The ``design.json`` dictionary of a design (JSON-ready: lists, floats, str).

    Raises
    ------
    DesignError
        If a value is not finite (no NaN is ever written).
    """
    plant, k = d.plant, d.plant.n_elements
    out = {
        "schema": SCHEMA,
        "plant": None if plant.parameters is None else dict(plant.parameters),
        "model": plant.to_dict(),
        "filter_gain": _flat(d.tfl.H),
        "tfl": {"L": _flat(d.tfl.L), "mu": float(d.tfl.mu),
                "crossover_rad_s": float(d.tfl.crossover_rad_s),
                "P": np.asarray(d.tfl.P).tolist()},
        "lqg_ltr": {"rho": float(d.lqg_ltr.rho), "linear_gain": float(d.lqg_ltr.linear_gain),
                    "control_gain": _flat(d.lqg_ltr.G)},
        "qlqg_ltr": {
            "W": float(d.options.W), "V": float(d.options.V),
            "operating_points": [_point_to_dict(op, plant.n, k) for op in d.operating_points],
            "dropped_operating_points": [{"R": float(x["R"]), "reason": str(x["reason"])} for x in d.dropped],
            "gain_rule": dict(d.gain_rule),
            "control_gain": _flat(d.G),
            "gain_from_R": d.gain_point_R(),     # the kept point whose G it is (None: not one point's)
            "describing_relation": _one_or_list(
                [{"sigma_z2": _flat(r["sigma_z2"]), "N_c": _flat(r["N_c"])} for r in d.relation], k),
            "nonlinearity": None if d.nonlinearity is None else _one_or_list(
                [{"x": _flat(x), "f": _flat(f)} for x, f in d.nonlinearity], k),
        },
        "specs": d.specs,
        "options": d.options.to_dict(),
    }
    try:
        json.dumps(out, allow_nan=False)
    except ValueError as exc:
        raise DesignError(f"the design holds a non-finite number and cannot be written: {exc}") from exc
    except TypeError as exc:
        raise DesignError(f"the design holds a value JSON cannot represent: {exc}") from exc
    return out


def _get(mapping, key, where):
    if not isinstance(mapping, Mapping) or key not in mapping:
        raise DesignError(f"design.json: missing key {key!r} in {where}")
    return mapping[key]


def design_from_dict(data):
    """Rebuild a :class:`~design.qlqg.Design` from its ``design.json`` dictionary.

    Raises
    ------
    DesignError
        For another schema or a missing or malformed entry (the message names it).
    """
    if not isinstance(data, Mapping):
        raise DesignError(f"design.json must hold an object, got {type(data).__name__}")
    schema = data.get("schema")
    if schema != SCHEMA:
        raise DesignError(f"design.json: schema {schema!r} is not {SCHEMA!r}")
    try:
        plant = plant_from_dict({"model": _get(data, "model", "the top level"),
                                 **({"plant": data["plant"]} if data.get("plant") is not None else {})})
        n, p, m, k = plant.n, plant.p, plant.m, plant.n_elements
        options = DesignOptions.from_dict(_get(data, "options", "the top level"))
        t = _get(data, "tfl", "the top level")
        tfl = TFL(L=np.array(_get(t, "L", "tfl"), dtype=float), mu=float(_get(t, "mu", "tfl")),
                  P=np.array(_get(t, "P", "tfl"), dtype=float),
                  H=np.array(_get(data, "filter_gain", "the top level"), dtype=float).reshape(n, p),
                  crossover_rad_s=float(_get(t, "crossover_rad_s", "tfl")))
        lq = _get(data, "lqg_ltr", "the top level")
        lqg = LQGLTR(rho=float(_get(lq, "rho", "lqg_ltr")),
                     linear_gain=float(_get(lq, "linear_gain", "lqg_ltr")),
                     G=np.array(_get(lq, "control_gain", "lqg_ltr"), dtype=float).reshape(m, n))
        q = _get(data, "qlqg_ltr", "the top level")
        rows = plant.input_rows()
        points = []
        for i, op in enumerate(_get(q, "operating_points", "qlqg_ltr")):
            where = f"qlqg_ltr.operating_points[{i}]"
            dg = _get(op, "describing_gain", where)
            X_t = np.array(_get(op, "covariance", where), dtype=float).reshape(2 * n, 2 * n)
            points.append(OperatingPoint(
                R=float(_get(op, "R", where)),
                G=np.array(_get(op, "control_gain", where), dtype=float).reshape(m, n),
                H=np.array(_get(op, "filter_gain", where), dtype=float).reshape(n, p),
                gains_plant=np.array(_as_list(_get(dg, "plant", where), k, where), dtype=float),
                gains_compensator=np.array(_as_list(_get(dg, "compensator", where), k, where),
                                           dtype=float),
                statistics=_stats(X_t, n, rows), iterations=int(_get(op, "iterations", where)),
                residual=float(_get(op, "residual", where)), record=[], S=None, jacobian=None))
        rel = _as_list(_get(q, "describing_relation", "qlqg_ltr"), k, "qlqg_ltr.describing_relation")
        relation = [{"sigma_z2": np.array(_get(r, "sigma_z2", "describing_relation"), dtype=float),
                     "N_c": np.array(_get(r, "N_c", "describing_relation"), dtype=float)} for r in rel]
        nl = _get(q, "nonlinearity", "qlqg_ltr")
        tables = None if nl is None else [
            (np.array(_get(t_, "x", "nonlinearity"), dtype=float),
             np.array(_get(t_, "f", "nonlinearity"), dtype=float))
            for t_ in _as_list(nl, k, "qlqg_ltr.nonlinearity")]
        return Design(plant=plant, options=options, tfl=tfl, lqg_ltr=lqg,
                      operating_points=tuple(points), gain_rule=dict(_get(q, "gain_rule", "qlqg_ltr")),
                      G=np.array(_get(q, "control_gain", "qlqg_ltr"), dtype=float).reshape(m, n),
                      relation=relation, nonlinearity=tables, specs=dict(data.get("specs") or {}),
                      dropped=tuple({"R": float(_get(x, "R", "dropped_operating_points")),
                                     "reason": str(_get(x, "reason", "dropped_operating_points"))}
                                    for x in q.get("dropped_operating_points") or ()))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, DesignError):
            raise
        raise DesignError(f"design.json is malformed: {exc}") from exc


def _new_temp(path, suffix):
    """Create an empty ``.<name>.<random><suffix>`` beside ``path``, mode 0666 minus the umask."""
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}{suffix}")
        try:
            # O_EXCL: never an existing file; 0o666: the kernel applies the umask, as for a
            # plain open(path, "w") (mkstemp would give 0600, reading the umask is not thread-safe).
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(f"no free temporary name beside {str(path)!r}")


@contextmanager
def atomic_path(path, *, suffix=".tmp"):
    """Write a file atomically: yield a temporary path that replaces ``path`` on success.

    The parent directory of ``path`` is created if missing, and an empty
    temporary file ``.<name>.<random><suffix>`` is created in it (same file
    system, so the final :func:`os.replace` is a rename; mode 0666 minus the
    umask, as a plain ``open(path, "w")`` gives). The caller writes the
    temporary file by name (``open``, ``zipfile``, ``savefig``, ...). When the
    block ends normally the file is moved over ``path``; on any exception
    (``KeyboardInterrupt`` too) it is removed and the exception propagates, so
    ``path`` holds either its previous content or the complete new one.

    Parameters
    ----------
    path : path-like
        The target file.
    suffix : str
        End of the temporary name (e.g. ``".png"`` for writers that pick the
        format from the extension).

    Yields
    ------
    Path
        The temporary file.

    Examples
    --------
    >>> with atomic_path("build/out.json") as tmp:      # doctest: +SKIP
    ...     tmp.write_text("{}", encoding="utf-8")
    """
    path = Path(path)
    if not path.name:
        raise ValueError(f"atomic_path: path must name a file, got {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_temp(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_design(d, path):
    """Write ``design.json`` atomically; returns the path written.

    The JSON text is produced first (so a design that cannot be represented
    leaves no file), written to a temporary file in the target directory,
    flushed to disk and moved over the target (:func:`atomic_path`).
    """
    path = Path(path)
    text = json.dumps(design_to_dict(d), indent=1, allow_nan=False) + "\n"
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def read_design(path):
    """Read ``design.json`` back into a :class:`~design.qlqg.Design`.

    Raises
    ------
    DesignError
        If the file is not valid JSON or not a ``qlqg-design/1`` design.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DesignError(f"cannot read design file {str(path)!r}: {exc.strerror or exc}") from exc
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except ValueError as exc:
        raise DesignError(f"{str(path)!r} is not valid JSON: {exc}") from exc
    return design_from_dict(data)


def _reject_constant(name):
    raise ValueError(f"non-finite number {name} is not allowed")


def _plant_file_options(data):
    """The options of a plant file's ``[design]`` and ``[specs]`` tables, or None without either."""
    if "design" not in data and "specs" not in data:
        return None
    table = data.get("design", {})
    if not isinstance(table, Mapping):
        raise DesignError(f"[design] must be a table of design options, got {table!r}")
    if "spec_bounds" in table:
        raise DesignError("[design] spec_bounds: give the spec bounds in their own [specs] table "
                          f"(keys {SpecBounds.keys()})")
    table = dict(table)
    if "specs" in data:
        table["spec_bounds"] = SpecBounds.from_dict(data["specs"])
    return DesignOptions.from_dict(table)


def load_plant_file(path):
    """Read a plant file (JSON ``.json`` or TOML ``.toml``).

    The file holds servo parameters (flat or in a ``plant`` table), or a
    numeric ``model`` (see :func:`design.plant.plant_from_dict`), and
    optionally a ``design`` table of :class:`~design.qlqg.DesignOptions` and a
    ``specs`` table of the bounds of specs 2-4 (:class:`~design.specs.SpecBounds`;
    missing keys take the paper's values).

    Example (TOML)::

        [plant]
        T_c = 0.2
        J_L = 0.05

        [design]
        rho = 0.02

        [specs]
        crossover_min_rad_s = 6
        crossover_max_rad_s = 15
        sensitivity_bound_dB = -15       # max |S| for w <= sensitivity_up_to_rad_s

    Returns
    -------
    plant : Plant
    options : DesignOptions or None
        ``None`` if the file has neither a ``design`` nor a ``specs`` table;
        the ``specs`` table is its ``spec_bounds``.

    Raises
    ------
    DesignError
        If the file cannot be read or parsed, or names an unknown key or a bad value.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DesignError(f"cannot read plant file {str(path)!r}: {exc.strerror or exc}") from exc
    suffix = path.suffix.lower()
    try:
        if suffix == ".toml":
            import tomllib
            data = tomllib.loads(raw.decode("utf-8"))
        elif suffix == ".json":
            data = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        else:
            raise DesignError(f"plant file {str(path)!r} must end in .json or .toml")
    except DesignError:
        raise
    except (ValueError, UnicodeDecodeError) as exc:   # tomllib.TOMLDecodeError is a ValueError
        raise DesignError(f"plant file {str(path)!r} cannot be parsed: {exc}") from exc
    if not isinstance(data, Mapping):
        raise DesignError(f"plant file {str(path)!r} must hold an object/table at the top level")
    try:
        plant = plant_from_dict({k: v for k, v in data.items() if k != "specs"})
        options = _plant_file_options(data)
    except DesignError as exc:
        raise DesignError(f"plant file {str(path)!r}: {exc}") from exc
    except TypeError as exc:
        raise DesignError(f"plant file {str(path)!r}: {exc}") from exc
    return plant, options
