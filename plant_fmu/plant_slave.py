"""FMI 2.0 co-simulation slave of the stick-slip servo plant (model identifier "Plant").

Plumbing only: the physics is ``plant_fmu.model.StickSlipServo`` and the FMI
machinery is ``qlqg.fmi.fmi_base.FmiSlaveBase``. Packaged by
``cosim.build.build_plant``; the module name is distinct from the controller's
(``controller_slave``) because pythonfmu imports slave scripts by name into one
process.

The start values of the servo parameters are the plant the FMU was built for:
``cosim.build.build_plant`` ships them as ``resources/plant.json`` (read when the
slave is instantiated, also by pythonfmu's builder, so the modelDescription's
start values and the instance's defaults are the same numbers); without that
file the paper's section 3 values (``SERVO_DEFAULTS``) are used.
"""
import json
import math
import os

from pythonfmu.enums import Fmi2Status

from qlqg.fmi.fmi_base import DefaultExperiment, FmiSlaveBase, nonnegative, pin_slave_module, positive
from plant_fmu.model import SERVO_DEFAULTS, StepError, StickSlipServo, describe_servo

pin_slave_module(globals())     # balances pythonfmu's release of this module's dict per instance

_PARAMETERS = (
    # name, unit, check, description
    ("J_m", "kg.m2", positive, "Motor and gearbox input inertia J_m (> 0)"),
    ("B_m", "N.m.s/rad", nonnegative, "Motor plus gearbox input shaft damping B_m (>= 0)"),
    ("N_G", None, positive, "Gear ratio N_G [-] (> 0)"),
    ("K_G", "N.m/rad", positive, "Gearbox stiffness measured at the output K_G (> 0)"),
    ("J_L", "kg.m2", positive, "Load and gearbox output shaft inertia J_L (> 0)"),
    ("T_c", "N.m", nonnegative, "Magnitude of the load Coulomb friction T_c (>= 0; 0: linear plant)"),
)
#: File name of the built-for plant parameters inside the FMU's ``resources/``.
PLANT_RESOURCE = "plant.json"

_STATES = (
    # output, start parameter, unit, description
    ("theta_L", "theta_L_start", "rad", "Load angle theta_L (state x1)"),
    ("omega_L", "omega_L_start", "rad/s", "Load angular velocity (state x2)"),
    ("twist", "twist_start", "rad", "Angular displacement of the gearbox output, theta_delta (state x3)"),
    ("omega_m", "omega_m_start", "rad/s", "Motor angular velocity (state x4)"),
)


class Plant(FmiSlaveBase):
    """Geared position servo with Coulomb stick-slip on the load (paper section 3, Fig. 3)."""

    description = (
        "Geared position servo (motor, compliant gearbox, load: the structure of the QLQG/LTR "
        "paper's section 3, Fig. 3) with real "
        "Coulomb stick-slip friction on the load: Eq. (36) with T_c*sgn(x2) in place of N_c*x2. "
        "Exact piecewise-linear stepping with located friction events; outputs have no direct "
        "feedthrough. Runs on CPython with NumPy (see documentation/index.html).")
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    state_schema = "qlqg-plant-state/1"

    def declare(self):
        self._vr_u = self.add_input("u", 0.0, "N.m", "Motor torque T_m delivered to the motor shaft")
        self._vr_tau_d = self.add_input("tau_d", 0.0, "N.m", "Disturbance torque acting on the load")
        x_knowns = {"theta_L": ("theta_L_start",), "omega_L": ("omega_L_start",),
                    "twist": ("twist_start",), "omega_m": ("omega_m_start",)}
        self._vr_x = tuple(
            self.add_output(name, 0.0, unit, desc + " at the end of the last step",
                            initial_depends=x_knowns[name])
            for name, _start, unit, desc in _STATES)
        self._vr_tau_f = self.add_output(
            "tau_f", 0.0, "N.m",
            "Friction torque acting on the load at the end of the last step: -T_c*sgn(omega_L) "
            "while slipping, minus the driving torque K_G*twist + tau_d (held over the step) while stuck")
        self._vr_stuck = self.add_output(
            "stuck", False, None, "True while the load is held by static friction (omega_L = 0 exactly)",
            type_="Boolean")
        start = self._built_for()
        self._start = dict(start)
        for name, unit, check, desc in _PARAMETERS:
            self.add_parameter(name, start[name], unit, desc, check)
        for name, start, unit, desc in _STATES:
            self.add_parameter(start, 0.0, unit, "Start value of " + desc[0].lower() + desc[1:])
        self._model = None

    def describe(self):
        """The class's description with the servo of the parameters' start values."""
        if self._resource_error:
            return f"{type(self).description} Its plant resource is not usable: it cannot be initialized."
        return f"{type(self).description} Start values: the servo {describe_servo(self._start)}."

    def _built_for(self):
        """Start values of the servo parameters: ``resources/plant.json``, else the paper's.

        A resource that is present but unusable is an error of the FMU (logged now,
        and initialization fails), never a silent fall-back to another servo.
        """
        start = dict(SERVO_DEFAULTS)
        self._resource_error = None
        path = os.path.join(str(self.resources or ""), PLANT_RESOURCE)
        if not os.path.isfile(path):
            return start
        try:
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
            for name, *_ in _PARAMETERS:
                value = data[name]
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    raise ValueError(f"{name} = {value!r} is not a finite number")
                start[name] = float(value)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self._resource_error = (f"the plant resource {path} is not usable: {exc}; "
                                    "the FMU cannot be initialized (rebuild it)")
            self.log(self._resource_error.replace("%", "%%"), Fmi2Status.error)
            return dict(SERVO_DEFAULTS)
        return start

    # ----------------------------------------------------------------- hooks
    def _new_model(self):
        p = {name: self.value(name) for name, *_ in _PARAMETERS}
        x0 = [self.value(start) for _name, start, *_ in _STATES]
        return StickSlipServo(x0=x0, u0=self.value("u"), tau_d0=self.value("tau_d"), **p)

    def _publish_model(self, m):
        vals = self._vals
        vx = self._vr_x
        (vals[vx[0]], vals[vx[1]], vals[vx[2]], vals[vx[3]],
         vals[self._vr_tau_f], vals[self._vr_stuck]) = m.outputs()

    def preview_outputs(self):
        try:
            self._publish_model(self._new_model())
        except ValueError:
            pass      # invalid values were already reported when set; keep the last outputs

    def initialize(self):
        if self._resource_error:
            return self._resource_error
        try:
            self._model = self._new_model()
        except ValueError as exc:
            return str(exc)
        self._publish_model(self._model)
        return None

    def step(self, t, h):
        vals = self._vals
        try:
            self._model.step(vals[self._vr_u], vals[self._vr_tau_d], h)
        except (ValueError, StepError) as exc:
            return str(exc)
        self._publish_model(self._model)
        return None

    def model_state(self):
        return self._model.get_state()

    def restore_model(self, data, values):
        p = {name: values[name] for name, *_ in _PARAMETERS}
        model = self._model
        if model is None or model.params != p:
            try:
                model = StickSlipServo(**p)
            except ValueError as exc:
                raise ValueError(f"FMU state parameters: {exc}") from None
        checked = model.check_state(data)

        def commit():
            model.set_state(checked)
            self._model = model
            self._publish_model(model)

        return commit
