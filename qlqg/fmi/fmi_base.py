"""Shared FMI 2.0 co-simulation plumbing over pythonfmu (one place for both FMUs).

Both the plant FMU and the controller FMUs ship this file, byte-identical, in
``resources/qlqg/fmi/``. A slave subclasses ``FmiSlaveBase``, declares its
variables in ``declare()`` and binds them to its model through four hooks;
everything else is here or in :mod:`qlqg.fmi.model_description`:

* the model description pythonfmu leaves out or gets wrong (``to_xml``):
  ``UnitDefinitions`` and units, ``ModelStructure/Outputs`` with the declared
  ``dependencies``, ``InitialUnknowns``, the ``DefaultExperiment``, and the
  capability flags (``needsExecutionTool="false"``, variable step size, FMU
  state get/set/serialize). The variable declarations (``add_input``,
  ``add_parameter``, ``add_output``) and ``to_xml`` are in
  :mod:`qlqg.fmi.model_description` (``ModelDescriptionMixin``, a base class of
  ``FmiSlaveBase``), which also holds ``UNIT_DEFINITIONS``, ``positive`` and
  ``nonnegative``, re-exported here;
* value checks (NaN/inf, ranges, fixed parameters after initialization) and
  call-order checks, reported through the FMI logger (``self.log``);
* FMU state get/set/serialize as JSON data restored field by field;
* status answers instead of exceptions.

Facts about pythonfmu (0.7) that shape this code
------------------------------------------------
* Any exception escaping a callback makes pythonfmu's C layer log it, answer
  fmi2Fatal and drop the Python instance. So no callback here lets one escape.
* Only ``do_step`` can answer a non-OK status: returning False gives
  fmi2Discard. ``fmi2SetReal`` and friends always answer fmi2OK unless they
  raise (fatal). Hence a rejected value is logged at fmi2Error status when it
  is set, the variable keeps its previous value, and every later ``doStep``
  answers fmi2Discard (naming the variable and the value) until the variable
  gets a valid value again, ``fmi2Reset`` is called or a saved FMU state is
  restored. The same holds for a failed initialization or state restore.
* ``fmi2Reset`` re-creates the Python instance (``__init__`` runs again), so a
  reset returns every variable to its start value and clears all errors.
* Log messages reach the importer only when it enables logging
  (``loggingOn`` at instantiation or ``fmi2SetDebugLogging``): pythonfmu's C
  layer drops them otherwise, also at fmi2Error status. So an error is also
  written once to the host process's stderr (``_mirror``; off with
  ``QLQG_FMU_STDERR=0``). What remains under FMPy's default use (``fmpy
  simulate X.fmu --start-values J_L -1``, ``simulate_fmu(start_values=...)``):
  the run still ends with exit code 0 and the rows up to the refused step,
  because FMPy reads fmi2Discard with ``fmi2Terminated`` as a normal early end;
  the only stronger answer, an exception (fmi2Fatal), kills the instance and
  can corrupt the embedded interpreter.
* The builder instantiates the class once at build time to write the model
  description: ``__init__`` and ``declare`` must stay cheap and free of side
  effects; models are built in ``exit_initialization_mode``.
* Each ``fmi2Instantiate`` re-executes the slave script's top level in its
  module namespace and releases that namespace once too often: every slave
  script calls ``pin_slave_module(globals())`` at its top level.
* At the host's ``exit()`` the Linux binary frees its interpreter state and
  then writes to the freed block (see ``guard_pythonfmu_exit``): every instance
  registers the ordered shutdown once per loaded binary.
* The logger's message is a printf format string: ``%`` is escaped.

Runtime requirements: a CPython with NumPy matching the one the FMU was built
with; see the FMU's ``documentation/index.html``.

Subclass contract
-----------------
declare()
    ``add_input`` / ``add_parameter`` / ``add_output`` calls only.
initialize() -> str | None
    Build the model from ``self.value(name)``; publish the outputs; return an
    error message instead of raising.
step(t, h) -> str | None
    Advance the model over [t, t+h] with the inputs held; publish outputs. On
    failure return a message and leave the model unchanged.
preview_outputs()
    Optional: publish outputs during initialization mode (before the model exists).
model_state() -> dict / restore_model(data, values) -> callable
    JSON-able model state, and a validator that raises ValueError or returns a
    zero-argument commit function (nothing may change before commit).
apply_tunable(name, value) -> str | None
    Optional: a tunable parameter changed after initialization.
"""
from __future__ import annotations

import json
import math
import os
import sys

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status
from pythonfmu.fmi2slave import Fmi2Slave

from qlqg.fmi.model_description import UNIT_DEFINITIONS, ModelDescriptionMixin, nonnegative, positive

__all__ = ["FmiSlaveBase", "DefaultExperiment", "positive", "nonnegative", "UNIT_DEFINITIONS",
           "pin_slave_module", "guard_pythonfmu_exit"]

# life-cycle phases
INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED = (
    "instantiated", "initialization", "stepping", "terminated")
_PHASES = (INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED)
_MAX_STATE_BYTES = 1 << 20
_INF = math.inf


#: References that keep slave-script module dicts alive (see ``pin_slave_module``).
_PINNED_MODULE_DICTS = []

#: Real paths of the FMU binaries whose exit is already guarded (see ``guard_pythonfmu_exit``).
_EXIT_GUARDED = set()


def pin_slave_module(module_globals):
    """Keep a slave script's module dict alive across instantiations; call as ``pin_slave_module(globals())``.

    pythonfmu 0.7's C runtime (``findClass`` in ``fmi2Instantiate``) re-executes the
    slave script in the cached module's namespace and then releases that namespace
    once more than it acquired it (``Py_DECREF`` of the borrowed ``PyModule_GetDict``).
    A slave script whose dict has few other references (e.g. a one-line script that
    only imports its class) is freed after the first instance, and the next
    ``fmi2Instantiate`` in the process fails or crashes. Called at the top level of
    the script, this adds one reference per execution, balancing each release.
    """
    _PINNED_MODULE_DICTS.append(module_globals)


def guard_pythonfmu_exit(resources):
    """Make the host's ``exit()`` shut the pythonfmu 0.7 runtime down in order (Linux).

    The binary pythonfmu 0.7 ships for Linux keeps its interpreter state in a
    static ``std::shared_ptr<PyState> pyState``, whose destructor is an exit
    handler (``__cxa_atexit``), and resets it once more in an ELF destructor
    (``onLibraryUnload`` -> ``finalizePythonInterpreter``: ``pyState = nullptr``).
    The binary has ``STB_GNU_UNIQUE`` symbols, so ``dlclose`` never unloads it and
    both run at the host's ``exit()``: first the exit handlers, which free the
    shared state's 128-byte control block, then the ELF destructors, which
    decrement a count inside the freed block. That corrupts glibc's free lists
    (valgrind: "Invalid read of size 4 ... in finalizePythonInterpreter ... 8 bytes
    inside a block of size 128 free'd"), and the next ``free`` of a host that
    frees more memory at exit aborts (``free(): corrupted unsorted chunks``; the
    FMU Compliance Checker in about a third of its runs).

    The workaround registers the binary's own ``finalizePythonInterpreter`` as an
    exit handler after the static one (exit handlers run last-registered first),
    so it resets ``pyState`` (and, when pythonfmu started the interpreter,
    finalizes it) while the state is alive; the static destructor and the ELF
    destructor then find an empty pointer and do nothing. The binary is marked
    ``RTLD_NODELETE`` (it is never unloaded anyway) so the handler stays mapped.
    Done once per loaded binary; it never raises (an instance must not fail for
    it), and does nothing off Linux (the Windows binary resets ``pyState`` in
    ``DllMain`` before the runtime's destructors) or outside an FMU (no
    ``resources``, or the binary is not loaded, e.g. at build time).
    """
    if not sys.platform.startswith("linux") or not resources:
        return False
    try:
        import ctypes
        from pathlib import Path
        binaries = Path(str(resources)).parent / "binaries" / "linux64"
        guarded = False
        for lib in sorted(binaries.glob("*.so")):
            key = os.path.realpath(lib)
            if key in _EXIT_GUARDED:
                guarded = True
                continue
            try:
                handle = ctypes.CDLL(key, mode=os.RTLD_NOW | os.RTLD_NOLOAD | os.RTLD_NODELETE)
                finalize = handle.finalizePythonInterpreter
            except (OSError, AttributeError):
                continue        # not loaded in this process, or not a pythonfmu binary
            cxa_atexit = ctypes.CDLL(None).__cxa_atexit
            cxa_atexit.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
            cxa_atexit.restype = ctypes.c_int
            if cxa_atexit(ctypes.cast(finalize, ctypes.c_void_p), None, None) == 0:
                _EXIT_GUARDED.add(key)
                guarded = True
        return guarded
    except Exception:       # noqa: BLE001 - a workaround must never fail the instance
        return False


class FmiSlaveBase(ModelDescriptionMixin, Fmi2Slave):
    """pythonfmu slave with complete model description, checks, statuses and state.

    Class attributes a subclass sets: ``description`` (str),
    ``default_experiment`` (``DefaultExperiment``), ``state_schema`` (str, names
    the FMU state format), optionally ``version``, ``author``, ``unit_definitions``.
    """

    description = None
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    state_schema = None
    license = "MIT"
    unit_definitions = UNIT_DEFINITIONS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        guard_pythonfmu_exit(self.resources)
        self.modelName = type(self).__name__
        self._vars = {}              # name -> Declaration
        self._by_vr = []             # vr -> Declaration
        self._vals = []              # vr -> current value (inputs, parameters, outputs)
        self._setters = {}           # vr -> Declaration for settable variables
        self._real_vrs = set()
        self._bool_vrs = set()
        self._invalid = {}           # name -> message of a rejected value
        self._error = None           # pending error: failed initialization or state restore
        self._phase = INSTANTIATED
        self._time = 0.0
        self._preview_dirty = True
        self.declare()
        self._real_vrs = frozenset(self._real_vrs)
        self._bool_vrs = frozenset(self._bool_vrs)
        self._fast_inputs = frozenset(v.vr for v in self._by_vr
                                      if v.kind == "input" and v.type == "Real" and v.check is None)

    # ------------------------------------------------------------ declaration
    def declare(self):
        """Declare the variables (subclass)."""
        raise NotImplementedError

    # ------------------------------------------------------------ for subclasses
    def value(self, name):
        """Current value of a variable by name."""
        return self._vals[self._vars[name].vr]

    def vr(self, name):
        """Value reference of a variable by name."""
        return self._vars[name].vr

    def publish(self, vr, value):
        """Set an output value (fast path: by value reference)."""
        self._vals[vr] = value

    @property
    def time(self):
        """Current communication point."""
        return self._time

    @property
    def phase(self):
        """Life-cycle phase: instantiated, initialization, stepping or terminated."""
        return self._phase

    def initialize(self):
        raise NotImplementedError

    def step(self, t, h):
        raise NotImplementedError

    def preview_outputs(self):
        """Publish outputs in initialization mode (optional)."""

    def model_state(self):
        return {}

    def restore_model(self, data, values):
        raise ValueError("this FMU does not restore a model state")

    def apply_tunable(self, name, value):
        return None

    # ------------------------------------------------------------ messages
    def _fail(self, msg):
        # the FMI logger's message is a printf format string: escape '%'
        self.log(msg.replace("%", "%%"), Fmi2Status.error)
        self._mirror(msg)

    def _mirror(self, msg):
        """Also write an error to the host process's stderr, once per message and instance.

        pythonfmu drops every log message of an instance made with ``loggingOn =
        fmi2False`` (FMPy's default), and the only non-fatal failure status it can
        answer is fmi2Discard, which FMPy's ``simulate_fmu`` reads as a normal early
        end (exit 0, two rows). The slave runs in the host's process, so its stderr
        is the user's terminal: the reason reaches a user who did not turn logging
        on. A host that shows the FMU's log itself sets ``QLQG_FMU_STDERR=0``
        (:mod:`qlqg.cosim.master` does).
        """
        if os.environ.get("QLQG_FMU_STDERR", "1") == "0":
            return
        seen = self.__dict__.setdefault("_mirrored", set())
        if msg in seen or len(seen) > 100:
            return
        seen.add(msg)
        try:
            stream = sys.__stderr__ or sys.stderr
            stream.write(f"{self.instance_name}: error: {msg}\n")
            stream.flush()
        except Exception:       # no stderr (a GUI host): the logger is all there is
            pass

    def _describe_invalid(self):
        return "; ".join(self._invalid.values())

    # ------------------------------------------------------------ set / get
    def _set_value(self, var, value, type_):
        name = var.name
        if var.type != type_:
            self._reject(var, value, f"is a {var.type}, not a {type_}")
            return
        if self._phase == TERMINATED:
            self._fail(f"set {name} = {value!r} ignored: the instance is terminated")
            return
        if var.kind == "parameter" and not var.tunable and self._phase == STEPPING:
            self._reject(var, value, "is a fixed parameter and cannot change after initialization")
            return
        if type_ == "Real":
            if not math.isfinite(value):
                self._reject(var, value, "is not finite")
                return
            if var.check is not None:
                why = var.check(value)
                if why is not None:
                    self._reject(var, value, why)
                    return
            if var.kind == "parameter" and var.tunable and self._phase == STEPPING:
                why = self.apply_tunable(name, value)
                if why is not None:
                    self._reject(var, value, why)
                    return
        else:
            value = bool(value)
        self._vals[var.vr] = value
        if self._invalid:
            self._invalid.pop(name, None)
        if self._phase != STEPPING:
            self._preview_dirty = True

    def _reject(self, var, value, why):
        msg = f"{var.kind} {var.name} = {value!r} rejected: {why} (valueReference {var.vr})"
        self._invalid[var.name] = msg
        self._fail(msg + "; the previous value is kept and doStep is refused until it is set "
                   "to a valid value, or fmi2Reset / an FMU state restore")

    def set_real(self, vrs, values):
        try:
            fast = self._fast_inputs
            vals = self._vals
            for vr, value in zip(vrs, values):
                # hot path: a finite value for an unchecked Real input
                if vr in fast and -_INF < value < _INF and not self._invalid:
                    vals[vr] = value
                    continue
                var = self._setters.get(vr)
                if var is None:
                    self._fail(self._bad_vr_msg("fmi2SetReal", vr))
                else:
                    self._set_value(var, value, "Real")
            self._preview_dirty = True
        except Exception as exc:          # never let pythonfmu drop the instance
            self._fail(f"fmi2SetReal failed: {type(exc).__name__}: {exc}")

    def set_boolean(self, vrs, values):
        try:
            for vr, value in zip(vrs, values):
                var = self._setters.get(vr)
                if var is None:
                    self._fail(self._bad_vr_msg("fmi2SetBoolean", vr))
                else:
                    self._set_value(var, value, "Boolean")
        except Exception as exc:
            self._fail(f"fmi2SetBoolean failed: {type(exc).__name__}: {exc}")

    def set_integer(self, vrs, values):
        self._fail(f"fmi2SetInteger: this FMU has no Integer variables (valueReferences {list(vrs)})")

    def set_string(self, vrs, values):
        self._fail(f"fmi2SetString: this FMU has no String variables (valueReferences {list(vrs)})")

    def _bad_vr_msg(self, fn, vr):
        if 0 <= vr < len(self._by_vr):
            v = self._by_vr[vr]
            return f"{fn}: {v.kind} {v.name} (valueReference {vr}) cannot be set"
        return f"{fn}: unknown valueReference {vr}"

    def _refresh_preview(self):
        self._preview_dirty = False
        try:
            self.preview_outputs()
        except Exception as exc:
            self._fail(f"computing the initial outputs failed: {type(exc).__name__}: {exc}")

    def get_real(self, vrs):
        if self._preview_dirty and self._phase != STEPPING:
            self._refresh_preview()
        if self._real_vrs.issuperset(vrs):
            vals = self._vals
            return [vals[vr] for vr in vrs]
        out = []
        for vr in vrs:
            if vr in self._real_vrs:
                out.append(self._vals[vr])
            else:
                self._fail(self._type_msg("fmi2GetReal", vr, "Real"))
                out.append(0.0)
        return out

    def get_boolean(self, vrs):
        if self._preview_dirty and self._phase != STEPPING:
            self._refresh_preview()
        out = []
        for vr in vrs:
            if vr in self._bool_vrs:
                out.append(bool(self._vals[vr]))
            else:
                self._fail(self._type_msg("fmi2GetBoolean", vr, "Boolean"))
                out.append(False)
        return out

    def get_integer(self, vrs):
        self._fail(f"fmi2GetInteger: this FMU has no Integer variables (valueReferences {list(vrs)})")
        return [0 for _ in vrs]

    def get_string(self, vrs):
        self._fail(f"fmi2GetString: this FMU has no String variables (valueReferences {list(vrs)})")
        return ["" for _ in vrs]

    def _type_msg(self, fn, vr, type_):
        if 0 <= vr < len(self._by_vr):
            v = self._by_vr[vr]
            return f"{fn}: {v.name} (valueReference {vr}) is a {v.type}, not a {type_}"
        return f"{fn}: unknown valueReference {vr}"

    # ------------------------------------------------------------ life cycle
    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        try:
            t0 = float(start_time)
            if not math.isfinite(t0):
                self._fail(f"setupExperiment: startTime = {start_time!r} is not finite; keeping {self._time!r}")
            elif self._phase == INSTANTIATED:
                self._time = t0
            else:
                self._fail(f"setupExperiment called in phase {self._phase!r}: ignored")
        except Exception as exc:
            self._fail(f"setupExperiment failed: {type(exc).__name__}: {exc}")

    def enter_initialization_mode(self):
        if self._phase != INSTANTIATED:
            self._fail(f"enterInitializationMode called in phase {self._phase!r}: ignored")
            return
        self._phase = INITIALIZATION

    def exit_initialization_mode(self):
        try:
            if self._phase != INITIALIZATION:
                self._error = (f"exitInitializationMode called in phase {self._phase!r} "
                               f"(call enterInitializationMode first); the FMU is not initialized")
                self._fail(self._error)
                return
            if self._invalid:
                self._error = "initialization failed: " + self._describe_invalid()
                self._fail(self._error)
                self._phase = STEPPING
                return
            why = self.initialize()
            self._phase = STEPPING
            if why:
                self._error = f"initialization failed: {why}"
                self._fail(self._error)
        except Exception as exc:
            self._phase = STEPPING
            self._error = f"initialization failed: {type(exc).__name__}: {exc}"
            self._fail(self._error)

    def terminate(self):
        self._phase = TERMINATED
        self._fast_inputs = frozenset()      # sets after terminate take the checked path

    def do_step(self, current_time, step_size):
        try:
            if self._phase != STEPPING or self._error is not None or self._invalid:
                return self._refuse_step(current_time)
            if not (step_size > 0.0 and math.isfinite(step_size)):
                self._fail(f"doStep at t = {current_time!r} refused: communicationStepSize "
                           f"h = {step_size!r} must be finite and > 0")
                return False
            if not math.isfinite(current_time):
                self._fail(f"doStep refused: currentCommunicationPoint = {current_time!r} is not finite")
                return False
            why = self.step(current_time, step_size)
            if why:
                self._fail(f"doStep at t = {current_time!r}, h = {step_size!r} discarded "
                           f"(state unchanged): {why}")
                return False
            self._time = current_time + step_size
            return True
        except Exception as exc:
            self._fail(f"doStep at t = {current_time!r}, h = {step_size!r} failed: "
                       f"{type(exc).__name__}: {exc}")
            return False

    def _refuse_step(self, t):
        if self._phase in (INSTANTIATED, INITIALIZATION):
            self._fail(f"doStep at t = {t!r} refused: called before exitInitializationMode "
                       f"(phase {self._phase!r})")
        elif self._phase == TERMINATED:
            self._fail(f"doStep at t = {t!r} refused: the instance is terminated")
        elif self._error is not None:
            self._fail(f"doStep at t = {t!r} refused: {self._error}; use fmi2Reset or restore "
                       f"a saved FMU state")
        else:
            self._fail(f"doStep at t = {t!r} refused: {self._describe_invalid()}")
        return False

    # ------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        try:
            if self._error is not None:
                # an instance in error has no consistent state to come back to
                return {"schema": self.state_schema,
                        "invalid": f"the FMU state was captured in error ({self._error})"}
            values = {v.name: self._vals[v.vr] for v in self._by_vr if v.kind != "output"}
            return {"schema": self.state_schema, "phase": self._phase, "time": self._time,
                    "values": values,
                    "model": self.model_state() if self._phase in (STEPPING, TERMINATED) else None}
        except Exception as exc:
            self._fail(f"fmi2GetFMUstate failed: {type(exc).__name__}: {exc}")
            return {"schema": None, "invalid": f"state capture failed: {exc}"}

    def _set_fmu_state(self, state):
        try:
            commit = self._validate_state(state)
        except ValueError as exc:
            commit = None
            why = str(exc)
        except Exception as exc:
            commit = None
            why = f"{type(exc).__name__}: {exc}"
        if commit is None:
            self._error = f"FMU state restore failed ({why})"
            self._fail(self._error + "; the instance keeps its previous state but refuses doStep "
                       "until fmi2Reset or a valid FMU state is restored")
            return
        commit()

    def _validate_state(self, state):
        """Check a state blob completely; return a commit function (changes nothing itself)."""
        if not isinstance(state, dict):
            raise ValueError(f"an FMU state must be a JSON object, got {type(state).__name__}")
        if "invalid" in state:
            raise ValueError(str(state["invalid"]))
        keys = {"schema", "phase", "time", "values", "model"}
        if set(state) != keys:
            raise ValueError(f"FMU state fields must be {sorted(keys)}, got {sorted(state)}")
        if state["schema"] != self.state_schema:
            raise ValueError(f"FMU state schema {state['schema']!r} is not {self.state_schema!r}")
        phase = state["phase"]
        if phase not in _PHASES:
            raise ValueError(f"FMU state phase {phase!r} is not one of {_PHASES}")
        t = state["time"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise ValueError(f"FMU state time {t!r} is not a finite number")
        values = state["values"]
        settable = {v.name: v for v in self._by_vr if v.kind != "output"}
        if not isinstance(values, dict) or set(values) != set(settable):
            got = sorted(values) if isinstance(values, dict) else type(values).__name__
            raise ValueError(f"FMU state values must be exactly {sorted(settable)}, got {got}")
        new_vals = {}
        for name, var in settable.items():
            x = values[name]
            if var.type == "Real":
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                    raise ValueError(f"FMU state value {name} = {x!r} is not a finite number")
                x = float(x)
                if var.check is not None and var.check(x) is not None:
                    raise ValueError(f"FMU state value {name} = {x!r} {var.check(x)}")
            elif not isinstance(x, bool):
                raise ValueError(f"FMU state value {name} = {x!r} is not a Boolean")
            new_vals[var.vr] = x
        model = state["model"]
        if phase in (STEPPING, TERMINATED):
            if not isinstance(model, dict):
                raise ValueError("FMU state of an initialized instance needs a model state")
            commit_model = self.restore_model(model, {self._by_vr[vr].name: x
                                                      for vr, x in new_vals.items()})
        else:
            if model is not None:
                raise ValueError(f"FMU state in phase {phase!r} must not carry a model state")
            commit_model = None

        def commit():
            for vr, x in new_vals.items():
                self._vals[vr] = x
            self._phase = phase
            self._time = float(t)
            self._invalid = {}
            self._error = None
            if commit_model is not None:
                commit_model()
            self._preview_dirty = True

        return commit

    @staticmethod
    def _fmu_state_to_bytes(state):
        return json.dumps(state, allow_nan=False, separators=(",", ":")).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state):
        # Called by pythonfmu on the class: no logger here, so a bad blob becomes a
        # marker that _set_fmu_state reports (never an exception).
        try:
            if len(state) > _MAX_STATE_BYTES:
                return {"invalid": f"serialized FMU state of {len(state)} bytes exceeds {_MAX_STATE_BYTES}"}

            def no_constants(name):
                raise ValueError(f"non-finite number {name} in FMU state")

            data = json.loads(bytes(state).decode("utf-8"), parse_constant=no_constants)
            if not isinstance(data, dict):
                return {"invalid": "serialized FMU state is not a JSON object"}
            return data
        except Exception as exc:
            return {"invalid": f"serialized FMU state is not valid: {type(exc).__name__}: {exc}"}
