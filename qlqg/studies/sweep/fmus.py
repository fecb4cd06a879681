"""The built FMUs of a sweep: loaded once on the client, shipped as bytes, written once per worker process."""
from __future__ import annotations

import hashlib
import io
import os
import sys
import tempfile
import threading
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from qlqg.studies.sweep import cases as _cases
from qlqg.studies.sweep.cases import CONTROLLERS, PLANT_FMU, PLANT_PARAMETERS
from qlqg.studies.sweep.columns import SweepError


@dataclass(frozen=True)
class FmuBundle:
    """The FMU files of a sweep, as bytes, with their content hashes.

    Attributes
    ----------
    files : dict
        File name (``Plant.fmu``, ``Controller.fmu``, ...) -> bytes.
    sha256 : dict
        File name -> SHA-256 hex digest of its bytes.
    """

    files: dict
    sha256: dict = field(default_factory=dict)
    kind: str = "python"

    @property
    def key(self):
        """Content hash of the whole bundle (names and bytes)."""
        h = hashlib.sha256()
        for name in sorted(self.sha256):
            h.update(name.encode() + b"\0" + self.sha256[name].encode() + b"\0")
        return h.hexdigest()

    def design_hash(self, controller):
        """16 hex digits of the SHA-256 of the ``resources/design.json`` in the controller's FMU
        (``""`` if it carries none)."""
        fmu = CONTROLLERS[controller][1]
        try:
            with zipfile.ZipFile(io.BytesIO(self.files[fmu])) as zf:
                return hashlib.sha256(zf.read("resources/design.json")).hexdigest()[:16]
        except (KeyError, zipfile.BadZipFile):
            return ""

    def case_hash(self, controller):
        """16 hex digits identifying the FMUs a case of ``controller`` runs."""
        fmu = CONTROLLERS[controller][1]
        text = f"{PLANT_FMU}:{self.sha256[PLANT_FMU]};{fmu}:{self.sha256[fmu]}"
        return hashlib.sha256(text.encode()).hexdigest()[:16]


#: FMU kinds of a ``qlqg build`` directory -> their sub-directory: the pythonfmu FMUs at its
#: top, their native C twins (:mod:`qlqg.artefacts.native`, no Python at run time) in ``native/``.
FMU_KINDS = {"native": "native", "python": ""}


def load_fmus(build_dir, controllers, fmus="python"):
    """Read the plant FMU and the controllers' FMUs from a ``qlqg build`` directory.

    Parameters
    ----------
    build_dir : path-like
        Directory with ``Plant.fmu``, ``Controller.fmu`` and/or ``ControllerLQG.fmu``
        (and their native twins in ``native/``).
    controllers : sequence of str
        Controller keys (see :data:`qlqg.studies.sweep.cases.CONTROLLERS`).
    fmus : {"python", "native"}
        Which FMUs: the pythonfmu ones, or the native twins in ``build_dir/native``.

    Returns
    -------
    FmuBundle

    Raises
    ------
    SweepError
        If the directory or an FMU is missing or an FMU is not a zip with a
        ``modelDescription.xml``.
    """
    controllers = _cases.check_controllers(controllers)
    if fmus not in FMU_KINDS:
        raise ValueError(f"fmus must be one of {', '.join(FMU_KINDS)}, got {fmus!r}")
    top = Path(build_dir)
    if not top.is_dir():
        raise SweepError(f"build directory {str(top)!r} does not exist; "
                         f"run `qlqg build` first (or give --build DIR)")
    build_dir = top / FMU_KINDS[fmus]
    names = [PLANT_FMU] + [CONTROLLERS[c][1] for c in controllers]
    files, sha = {}, {}
    for name in names:
        path = build_dir / name
        if not path.is_file():
            raise SweepError(f"{str(path)!r} not found; run `qlqg build --out {top}` first"
                             + (" (it builds the native FMUs in native/)" if fmus == "native" else ""))
        data = path.read_bytes()
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as z:
                z.getinfo("modelDescription.xml")
        except (zipfile.BadZipFile, KeyError):
            raise SweepError(f"{str(path)!r} is not an FMU (not a zip with a "
                             f"modelDescription.xml)") from None
        files[name] = data
        sha[name] = hashlib.sha256(data).hexdigest()
    return FmuBundle(files, sha, fmus)


def plant_nominal(bundle):
    """Nominal plant parameters: the start values of the plant FMU's parameters.

    Returns
    -------
    dict
        ``{name: start value}`` for each name in :data:`qlqg.studies.sweep.cases.PLANT_PARAMETERS`.

    Raises
    ------
    SweepError
        If the plant FMU lacks one of them or has no numeric start value.
    """
    import fmpy

    with tempfile.TemporaryDirectory(prefix="qlqg-md-") as tmp:
        path = os.path.join(tmp, PLANT_FMU)
        with open(path, "wb") as f:
            f.write(bundle.files[PLANT_FMU])
        md = fmpy.read_model_description(path)
    by_name = {v.name: v for v in md.modelVariables}
    nominal = {}
    for name in PLANT_PARAMETERS:
        v = by_name.get(name)
        if v is None or v.causality != "parameter" or v.start is None:
            raise SweepError(f"{PLANT_FMU} has no parameter {name!r} with a start value; "
                             f"a sweep varies {', '.join(PLANT_PARAMETERS)}")
        nominal[name] = float(v.start)
    return nominal


_WORKER_FMUS = {}          # bundle key -> {file name: local path}; one per worker process
_WORKER_LOCK = threading.Lock()


def _worker_fmu_paths(bundle):
    """Write the bundle's FMUs to this process's local directory, once per content hash.

    In a Dask worker the directory is inside the worker's ``local_directory``,
    which Dask removes when the worker closes; elsewhere a temporary directory.
    """
    key = bundle.key
    with _WORKER_LOCK:
        paths = _WORKER_FMUS.get(key)
        if paths is not None and all(os.path.isfile(p) for p in paths.values()):
            return paths
        base = tempfile.gettempdir()
        distributed = sys.modules.get("distributed")    # not loaded: not a Dask worker (and not loaded
        if distributed is not None:                     # for this: a serial run's import would cost 0.3 s)
            try:
                base = distributed.get_worker().local_directory
            except ValueError:
                pass
        root = os.path.join(base, "qlqg-fmus", key[:16])
        os.makedirs(root, exist_ok=True)
        paths = {}
        for name, data in bundle.files.items():
            path = os.path.join(root, name)
            if not (os.path.isfile(path) and _file_sha256(path) == bundle.sha256[name]):
                # Written here, not by design.io.atomic_path: a worker runs FMUs, and the
                # design package (scipy, plant_fmu) loaded beside them makes a fatally failed
                # pythonfmu instance crash the process now and then (see qlqg.cosim.master.write_csv).
                tmp = f"{path}.{os.getpid()}.tmp"
                with open(tmp, "wb") as f:
                    f.write(data)
                os.replace(tmp, path)   # never a half-written FMU under the final name
            paths[name] = path
        _WORKER_FMUS[key] = paths
        return paths


def _file_sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
