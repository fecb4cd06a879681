"""Build the FMUs with pythonfmu's builder: atomic, self-contained, reproducible in layout.

``build_fmu`` is the generic step (a slave script plus the project files it needs
at run time -> ``<ModelIdentifier>.fmu``), written to a temporary name in the
destination directory and moved into place with ``os.replace``, so a failed
build never leaves a half-written ``.fmu``. ``build_plant`` and
``build_controllers`` package this project's FMUs on top of it.

What goes into an FMU's ``resources/`` (pythonfmu's runtime imports it there):
the slave script, pythonfmu's own Python files (added by pythonfmu), and the
runtime packages staged by ``stage_package``: ``qlqg.fmi`` with only
:data:`FMI_RUNTIME_FILES` (the shared FMI plumbing), and for the plant
``plant_fmu`` with only :data:`PLANT_RUNTIME_FILES` (the standard library and
NumPy are all they import). Every FMU that ships one of
these packages ships the same bytes, because pythonfmu imports modules by name
into one process shared by all FMUs.
"""
from __future__ import annotations

import contextlib
import importlib
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

__all__ = ["build_fmu", "build_plant", "stage_package", "stage_fmi_runtime", "PLANT_RUNTIME_FILES",
           "PLANT_SCRIPT", "build_controllers", "CONTROLLERS"]

_ROOT = Path(__file__).resolve().parents[2]
#: Slave script of the plant FMU.
PLANT_SCRIPT = _ROOT / "plant_fmu" / "plant_slave.py"
#: Slave script of the benchmark gain FMU.
#: The runtime part of ``plant_fmu`` (the servo model and its exact flows).
PLANT_RUNTIME_FILES = ("__init__.py", "model.py", "flow.py", "modal_signal.py")
#: The shared FMI plumbing of every pythonfmu FMU of the project (``qlqg.fmi``).
FMI_COMMON_DIR = _ROOT / "qlqg" / "fmi"
FMI_RUNTIME_FILES = ("__init__.py", "fmi_base.py", "model_description.py")

_DOC = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{name}</title></head>
<body>
<h1>{name}</h1>
<p>{description}</p>
<h2>Running this FMU</h2>
<p>This FMI 2.0 co-simulation FMU was made with PythonFMU: its binary embeds a
CPython interpreter and runs the Python model in <code>resources/</code>.
It needs, at run time, CPython {py} (the version it was built with) with NumPy
installed; nothing else (<code>needsExecutionTool="false"</code>).</p>
<ul>
<li>From a Python host (FMPy, ...), the host's own interpreter is used: install NumPy in it.</li>
<li>From a non-Python host on Linux, make libpython visible and tell it where the
standard library and NumPy are, for example<br>
<code>LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libpython{py}.so PYTHONHOME=/usr
PYTHONPATH=/path/to/site-packages your-tool ...</code><br>
(with a virtual environment: <code>PYTHONHOME</code> = the base installation,
<code>PYTHONPATH</code> = the venv's <code>site-packages</code>).</li>
</ul>
<p>Errors (bad values, wrong call order) are reported through the FMI logger;
enable logging (<code>loggingOn</code>) to see them. A rejected value makes the
next <code>fmi2DoStep</code> answer <code>fmi2Discard</code>.</p>
</body></html>
"""


def stage_package(package_dir, files, dest_dir):
    """Copy the named files of a package into ``dest_dir/<package name>/``.

    Parameters
    ----------
    package_dir : path-like
        The package directory (e.g. ``plant_fmu/``).
    files : iterable of str
        File names inside it to ship.
    dest_dir : path-like
        Staging directory.

    Returns
    -------
    Path
        The staged package directory, to pass in ``project_files``.

    Raises
    ------
    FileNotFoundError
        If a listed file does not exist.
    """
    src = Path(package_dir)
    out = Path(dest_dir) / src.name
    out.mkdir(parents=True, exist_ok=True)
    for name in files:
        f = src / name
        if not f.is_file():
            raise FileNotFoundError(f"stage_package: {f} does not exist")
        shutil.copyfile(f, out / name)
    return out


def stage_fmi_runtime(dest_dir):
    """Stage ``qlqg.fmi`` (only :data:`FMI_RUNTIME_FILES`) as ``dest_dir/qlqg/fmi/``.

    The FMU ships ``qlqg/`` without an ``__init__.py``: a namespace portion. A host with
    qlqg-servo installed then imports its regular ``qlqg`` package whatever the order of
    ``sys.path`` (a regular package wins over a portion), so an FMU loaded first, as in a
    Dask worker, cannot shadow ``qlqg.studies`` and the rest; a host without it imports
    ``qlqg.fmi`` from the FMU's ``resources/``.

    Returns
    -------
    Path
        ``dest_dir/qlqg``, to pass in ``project_files``.
    """
    top = Path(dest_dir) / "qlqg"
    top.mkdir(parents=True, exist_ok=True)
    stage_package(FMI_COMMON_DIR, FMI_RUNTIME_FILES, top)
    return top


def _check_fmu(path, model_identifier):
    """Sanity checks of a freshly built FMU before it is moved into place."""
    with zipfile.ZipFile(path) as zf:
        bad = zf.testzip()
        if bad is not None:
            raise RuntimeError(f"built FMU {path} is corrupt at {bad}")
        names = set(zf.namelist())
        if "modelDescription.xml" not in names:
            raise RuntimeError(f"built FMU {path} has no modelDescription.xml")
        if not any(n.startswith("binaries/") for n in names):
            raise RuntimeError(f"built FMU {path} has no binaries (pythonfmu's builder found none)")
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None or cs.get("modelIdentifier") != model_identifier:
        raise RuntimeError(f"built FMU {path}: modelIdentifier is not {model_identifier!r}")


def build_fmu(script, dest_dir, project_files=(), *, model_identifier=None, documentation=True):
    """Build one FMU from a pythonfmu slave script, atomically.

    Parameters
    ----------
    script : path-like
        The slave script (module name = file stem; must be unique across FMUs).
    dest_dir : path-like
        Output directory (created if needed).
    project_files : iterable of path-like
        Files or directories copied into ``resources/`` (see ``stage_package``).
    model_identifier : str, optional
        Expected model identifier (class name of the slave); default: the
        script's class as pythonfmu finds it. Checked on the result.
    documentation : bool
        Add ``documentation/index.html`` with the run-time requirements.

    Returns
    -------
    Path
        ``dest_dir/<ModelIdentifier>.fmu``.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing script / project file, or a script that is not a ``.py`` file.
    RuntimeError
        The builder failed or produced a malformed FMU; nothing is written then.
    """
    with _installed_pythonfmu_files():
        return _build_fmu(script, dest_dir, project_files, model_identifier, documentation)


@contextlib.contextmanager
def _installed_pythonfmu_files():
    """pythonfmu's builder copying the installed pythonfmu's files, whatever module it is.

    A pythonfmu FMU run in this process (through FMPy or the master) before pythonfmu was
    imported here imports the copy of pythonfmu in its own ``resources/`` and leaves it in
    ``sys.modules``. The builder takes the files it puts in every FMU (its Python files,
    ``binaries/``) from its own folder (``pythonfmu.builder.HERE``): from that copy, which
    has no binaries and is deleted after the run, it built FMUs without binaries.
    """
    from importlib import metadata

    from pythonfmu import builder

    installed = Path(metadata.distribution("pythonfmu").locate_file("pythonfmu"))
    here = builder.HERE
    if Path(here).resolve() == installed.resolve():
        yield
        return
    builder.HERE = installed
    try:
        yield
    finally:
        builder.HERE = here


def _build_fmu(script, dest_dir, project_files, model_identifier, documentation):
    from pythonfmu.builder import FmuBuilder, get_model_class

    script = Path(script).resolve()
    if not script.is_file():
        raise FileNotFoundError(f"build_fmu: slave script {script} does not exist")
    if script.suffix != ".py":
        raise ValueError(f"build_fmu: slave script must be a .py file, got {script}")
    project_files = [Path(p) for p in project_files]
    for p in project_files:
        if not p.exists():
            raise FileNotFoundError(f"build_fmu: project file {p} does not exist")
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)

    # pythonfmu's builder puts the script's folder on sys.path and imports the
    # script as a top-level module; undo both so that the building process later
    # imports the slave from the FMU's resources, like any importer.
    saved_path = list(sys.path)
    module_name = script.stem
    had_module = module_name in sys.modules
    try:
        with tempfile.TemporaryDirectory(prefix=".build-", dir=dest_dir) as tmp:
            tmp = Path(tmp)
            sys.path.insert(0, str(script.parent))
            importlib.invalidate_caches()
            ident = model_identifier or get_model_class(script).__name__
            doc_dir = None
            if documentation:
                # the instance's own description (a slave names the servo it was built for in
                # describe()), as the builder writes it into modelDescription.xml: build once to read it
                probe = tmp / "probe"
                probe.mkdir()
                try:
                    probed = Path(FmuBuilder.build_FMU(script, dest=probe, project_files=project_files))
                    with zipfile.ZipFile(probed) as zf:
                        desc = ElementTree.fromstring(zf.read("modelDescription.xml")).get("description")
                except Exception as exc:
                    raise RuntimeError(f"building {script.name} failed: {type(exc).__name__}: {exc}") from exc
                doc_dir = tmp / "doc"
                doc_dir.mkdir()
                desc = desc or getattr(get_model_class(script), "description", None) or ident
                py = f"{sys.version_info.major}.{sys.version_info.minor}"
                (doc_dir / "index.html").write_text(
                    _DOC.format(name=ident, description=_html(desc), py=py), encoding="utf-8")
            out_dir = tmp / "out"
            out_dir.mkdir()
            try:
                built = FmuBuilder.build_FMU(script, dest=out_dir, project_files=project_files,
                                             documentation_folder=doc_dir)
            except Exception as exc:
                raise RuntimeError(f"building {script.name} failed: {type(exc).__name__}: {exc}") from exc
            built = Path(built)
            if built.name != f"{ident}.fmu":
                raise RuntimeError(f"builder wrote {built.name}, expected {ident}.fmu")
            _check_fmu(built, ident)
            target = dest_dir / built.name
            os.replace(built, target)
    finally:
        sys.path[:] = saved_path
        if not had_module:
            sys.modules.pop(module_name, None)
    return target


def _html(text):
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def build_plant(out_dir, parameters=None):
    """Build ``Plant.fmu`` (the stick-slip servo) into ``out_dir``; return its path.

    Parameters
    ----------
    out_dir : path-like
        Output directory (created if needed).
    parameters : mapping of str to float, optional
        The servo the FMU is built for (``J_m, B_m, N_G, K_G, J_L, T_c``, paper
        section 3): shipped as ``resources/plant.json`` and so the start values of
        the FMU's parameters. Default: the paper's (``SERVO_DEFAULTS``).

    Raises
    ------
    ValueError
        A missing, unknown or non-physical parameter (checked by the plant model's
        own ``validate_servo_parameters`` before anything is built).
    """
    import json

    from plant_fmu.model import SERVO_DEFAULTS, validate_servo_parameters

    if parameters is None:
        parameters = SERVO_DEFAULTS
    parameters = dict(parameters)
    missing = sorted(set(SERVO_DEFAULTS) - set(parameters))
    unknown = sorted(set(parameters) - set(SERVO_DEFAULTS))
    if missing or unknown:
        raise ValueError(f"build_plant: parameters must be exactly {sorted(SERVO_DEFAULTS)}; "
                         f"missing {missing}, unknown {unknown}")
    for name, v in parameters.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"build_plant: {name} must be a number, got {v!r}")
    validate_servo_parameters(**{k: float(v) for k, v in parameters.items()})
    with tempfile.TemporaryDirectory(prefix="qlqg-plant-stage-") as stage:
        pkgs = [stage_fmi_runtime(stage),
                stage_package(PLANT_SCRIPT.parent, PLANT_RUNTIME_FILES, stage)]
        resource = Path(stage) / "plant.json"
        resource.write_text(json.dumps({k: float(parameters[k]) for k in SERVO_DEFAULTS}, indent=2) + "\n",
                            encoding="utf-8")
        return build_fmu(PLANT_SCRIPT, out_dir, [*pkgs, resource], model_identifier="Plant")


# ---------------------------------------------------------------- controllers
#: The compensator slaves' module (both classes) and its runtime package files.
CONTROLLER_MODULE = _ROOT / "controller_fmu" / "controller_slave.py"
#: Shipped whole in every controller FMU (the compensators' and the PID's): one process shares the package.
CONTROLLER_RUNTIME_FILES = ("__init__.py", "model.py", "piecewise.py", "controller_slave.py", "pid.py",
                            "pid_slave.py")
#: FMU model identifier -> (compensator kind, generated slave-script module name).
CONTROLLERS = {"Controller": ("qlqg", "controller_qlqg_slave"),
               "ControllerLQG": ("lqg", "controller_lqg_slave")}


def build_controllers(design_path, out_dir):
    """Build ``Controller.fmu`` (QLQG/LTR) and ``ControllerLQG.fmu`` (LQG/LTR) from a design.

    Each FMU carries the design as ``resources/design.json`` (read at instantiation),
    the runtime packages ``controller_fmu`` (model and slaves), ``plant_fmu`` (the servo
    physics and exact flows) and ``qlqg.fmi`` (the FMI plumbing; both the same bytes as
    in ``Plant.fmu``),
    and a one-line slave script of its own, ``controller_qlqg_slave.py`` /
    ``controller_lqg_slave.py``, importing its class from
    ``controller_fmu.controller_slave``: pythonfmu's runtime picks the slave class by
    inspecting the slave script, and module names are shared by all FMUs of a process.

    Parameters
    ----------
    design_path : path-like
        A ``design.json`` (schema ``qlqg-design/1``).
    out_dir : path-like
        Output directory (created if needed).

    Returns
    -------
    dict
        ``{"Controller": Path, "ControllerLQG": Path}``.

    Raises
    ------
    FileNotFoundError
        If ``design_path`` does not exist.
    ValueError
        If the design is not valid JSON or not a usable design for either compensator
        (checked before anything is built; nothing is written then).
    RuntimeError
        A build failed. Both FMUs are built in a staging directory first and moved into
        place only when both succeeded, so a failure changes no file in ``out_dir``.
    """
    import json

    from controller_fmu.model import design_parts

    design_path = Path(design_path)
    if not design_path.is_file():
        raise FileNotFoundError(f"build_controllers: design file {design_path} does not exist")
    try:
        data = json.loads(design_path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise ValueError(f"build_controllers: {design_path} is not valid JSON: {exc}") from None
    for kind, _ in CONTROLLERS.values():
        try:
            design_parts(data, kind)
        except ValueError as exc:
            raise ValueError(f"build_controllers: {design_path}: {exc}") from None
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    built = {}
    with tempfile.TemporaryDirectory(prefix="qlqg-controller-stage-") as stage, \
            tempfile.TemporaryDirectory(prefix=".controllers-", dir=out_dir) as fresh:
        stage = Path(stage)
        pkgs = [stage_fmi_runtime(stage / "pkg"),
                stage_package(PLANT_SCRIPT.parent, PLANT_RUNTIME_FILES, stage / "pkg"),
                stage_package(CONTROLLER_MODULE.parent, CONTROLLER_RUNTIME_FILES, stage / "pkg")]
        resource = stage / "design.json"
        shutil.copyfile(design_path, resource)
        for ident, (_kind, module) in CONTROLLERS.items():
            script = stage / f"{module}.py"
            script.write_text(f'"""Slave script of {ident}.fmu (see controller_fmu.controller_slave)."""\n'
                              f"from qlqg.fmi.fmi_base import pin_slave_module\n"
                              f"from controller_fmu.controller_slave import {ident}\n\n"
                              f"pin_slave_module(globals())\n",
                              encoding="utf-8")
            built[ident] = build_fmu(script, fresh, [*pkgs, resource], model_identifier=ident)
            script.unlink()
        out = {}
        for ident, path in built.items():          # both built: move them into place
            out[ident] = out_dir / path.name
            os.replace(path, out[ident])
    return out
