"""design.json and plant files on disk: atomic writes, read and write, plant files.

* :func:`write_design` / :func:`read_design`: the file, written atomically
  (a temporary file in the target directory, then :func:`os.replace`), so a
  reader never sees a half-written design.
* :func:`load_plant_file`: a plant file (JSON or TOML) -> plant and options.
* :func:`atomic_path`: the atomic-write step itself, shared by every writer of
  the project (design.json, CSV, JSON, PNG, report, SSP, FMU files).
* :func:`design_to_dict` / :func:`design_from_dict` and :data:`SCHEMA`: a
  :class:`~design.record.Design` and its JSON dictionary (schema
  ``qlqg-design/1``, its layout described there), which live with the data
  classes in :mod:`design.record` and are named here too. The modules whose
  data this one reads and writes never import it.
"""
from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path

from .errors import DesignError
from .plant import plant_from_dict
from .record import SCHEMA, DesignOptions, design_from_dict, design_to_dict
from .specs import SpecBounds, checked_table
from .step_specs import STEP_SPEC_KEYS, StepSpecs

__all__ = [
    "SCHEMA",
    "design_to_dict",
    "design_from_dict",
    "write_design",
    "read_design",
    "load_plant_file",
    "atomic_path",
]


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
    """Read ``design.json`` back into a :class:`~design.record.Design`.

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
        specs = checked_table(data["specs"], SpecBounds.keys() + list(STEP_SPEC_KEYS),
                              "spec bounds (specs 2-4) and time-domain specs")
        table["spec_bounds"] = SpecBounds.from_dict({k: v for k, v in specs.items() if k in SpecBounds.keys()})
        table["step_specs"] = StepSpecs.from_dict({k: v for k, v in specs.items() if k in STEP_SPEC_KEYS})
    return DesignOptions.from_dict(table)


def load_plant_file(path):
    """Read a plant file (JSON ``.json`` or TOML ``.toml``).

    The file holds servo parameters (flat or in a ``plant`` table), or a
    numeric ``model`` (see :func:`design.plant.plant_from_dict`), and
    optionally a ``design`` table of :class:`~design.record.DesignOptions` and a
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
