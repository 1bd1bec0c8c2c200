"""The gear's model spec GEAR (GearTransmission, FMI 2.0 and 3.0; the native FMU's table too).

The variable table is made from the library's parameter metadata and the solver settings, so each
default and range is stated once; the spec starts a stepper of `fracgear.solvers`, steps it and
reads its outputs. The FMI plumbing that serves it is :class:`fracgear.fmi.slave.Slave`.
"""
from __future__ import annotations

import math

import numpy as np

from ..model.train import LOSS_PARAMETERS, MESH_PARAMETERS, MESH_SWITCHES, PARAMETERS, TRAIN_PARAMETERS, GearTrain
from ..parameters import Choice, Parameter, Switch
from ..solvers import SOLVERS, make_stepper
from ..solvers.base import ENERGY_OUTPUT_NAMES, MESH_OUTPUT_NAMES, OUTPUT_NAMES
from ..solvers.linalg import one_blas_thread
from ..solvers.settings import EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE, TOLERANCE
from .spec import Deferred, ModelSpec, Settings
from .variables import Var, check_table, parameter_variable

GEAR_DESCRIPTION = ("Two-stage spur gear transmission with fractional Kelvin-Voigt tooth coupling "
                    "(Hedrih & Nikolic-Stanojevic 2010, corrected): torque inputs, angle/speed/"
                    "mesh deflection/tooth force outputs")
SOLVER_TEXT = {
    "memory": "exact stepping of a sum-of-exponentials kernel, any step",
    "modal": "the paper's modal series, needs proportional coupling",
    "reference": "full-history Newmark scheme, constant step",
}
QUASI_STATIC = Switch("start_quasi_static", False,
                      "start in the quasi-static state of the initial torques (mesh deflections balancing "
                      "them, no start-up transient) on top of the initial angles")
SHAFTS = (("in", "pinion shaft (gear 1)"), ("mid", "intermediate shaft (gears 2 and 3)"),
          ("out", "output shaft (gear 4)"))
INITIAL_ANGLES = tuple(
    Parameter(f"theta_{key}_0", 0.0, "rad", f"initial angle of the {shaft}, positive in its running direction",
              minimum=-math.inf) for key, shaft in SHAFTS)
INITIAL_SPEEDS = tuple(
    Parameter(f"omega_{key}_0", 0.0, "rad/s", f"initial angular speed of the {shaft}, positive in its running "
              "direction", minimum=-math.inf, display_unit="rpm") for key, shaft in SHAFTS)
TORQUES = (
    Var("tau_in", "real", "input", "driving torque on the pinion shaft, positive in its running direction",
        unit="N.m", start=0.0, index=0),
    Var("tau_mid", "real", "input", "external torque on the intermediate shaft (normally 0), positive in its "
        "running direction", unit="N.m", start=0.0, index=1),
    Var("tau_out", "real", "input", "external torque on the output shaft, positive in its running direction "
        "(a resisting load is negative)", unit="N.m", start=0.0, index=2),
)
_GEAR_OUTPUTS = {
    "theta_in": ("angle of the pinion shaft, positive in its running direction", "rad", None),
    "theta_mid": ("angle of the intermediate shaft, positive in its running direction", "rad", None),
    "theta_out": ("angle of the output shaft, positive in its running direction", "rad", None),
    "omega_in": ("angular speed of the pinion shaft", "rad/s", "rpm"),
    "omega_mid": ("angular speed of the intermediate shaft", "rad/s", "rpm"),
    "omega_out": ("angular speed of the output shaft", "rad/s", "rpm"),
    "delta_1": ("stage 1 mesh deflection along the line of action, r_1*theta_in - r_2*theta_mid "
                "(positive when the pinion leads)", "m", None),
    "delta_2": ("stage 2 mesh deflection along the line of action, r_3*theta_mid - r_4*theta_out "
                "(positive when the intermediate shaft leads)", "m", None),
    "F_mesh_1": ("stage 1 tooth force c_1*delta_1 + c_alpha_1*D^alpha_1 delta_1 "
                 "(positive when it resists the pinion and drives the intermediate shaft)", "N", None),
    "F_mesh_2": ("stage 2 tooth force c_2*delta_2 + c_alpha_2*D^alpha_2 delta_2 "
                 "(positive when it resists the intermediate shaft and drives the output shaft)", "N", None),
    "contact_1": ("stage 1 contact state: 1 front flanks in contact, 0 separated (or the force limited to 0), "
                  "-1 back flanks in contact (without backlash the sign of F_mesh_1)", None, None),
    "contact_2": ("stage 2 contact state: 1 front flanks in contact, 0 separated (or the force limited to 0), "
                  "-1 back flanks in contact (without backlash the sign of F_mesh_2)", None, None),
    "mesh_frequency_1": ("stage 1 mesh (tooth-passing) frequency z_1*|omega_in|/(2*pi)", "Hz", None),
    "mesh_frequency_2": ("stage 2 mesh (tooth-passing) frequency z_3*|omega_mid|/(2*pi)", "Hz", None),
    "dynamic_factor_1": ("stage 1 dynamic factor F_mesh_1/F_static_1, F_static_1 the quasi-static tooth force "
                         "of the torques of the last step (0 when that is 0)", "1", None),
    "dynamic_factor_2": ("stage 2 dynamic factor F_mesh_2/F_static_2, F_static_2 the quasi-static tooth force "
                         "of the torques of the last step (0 when that is 0)", "1", None),
    "heat_flow": ("power dissipated now: bearing drag, mesh friction (efficiencies below 1) and the fractional "
                  "tooth damping, with the work of a force limit or damping bound where one acts (NaN with "
                  "solver 'modal' or 'reference')", "W", None),
    "energy_dissipated": ("energy dissipated since the start, the time integral of heat_flow (NaN with solver "
                          "'modal' or 'reference')", "J", None),
    "energy_stored": ("energy stored in the train: kinetic energy of the shafts and elastic energy of the meshes "
                      "(tooth springs and the fractional elements' internal springs); the work of the torque "
                      "inputs equals its change plus energy_dissipated (NaN with solver 'modal' or 'reference')",
                      "J", None),
}
_INTEGER_OUTPUTS = ("contact_1", "contact_2")
MESH_SETTINGS = (*MESH_PARAMETERS, EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE, *MESH_SWITCHES)


def solver_choice(solvers=SOLVERS) -> Choice:
    """The ``solver`` setting offering `solvers` (a native FMU may offer only "memory")."""
    unknown = set(solvers) - set(SOLVERS)
    if unknown or not solvers:
        raise ValueError(f"solvers {solvers!r}: valid values are {', '.join(SOLVERS)}")
    text = "; ".join(f"{s!r}: {SOLVER_TEXT[s]}" for s in solvers)
    return Choice("solver", solvers[0], tuple(solvers),
                  f"solver: {', '.join(repr(s) for s in solvers)} ({text})")


def gear_variables(solvers=SOLVERS) -> tuple[Var, ...]:
    """The gear's variable table, in value-reference order: the gear parameters, the settings
    (solver, tolerance, initial angles and speeds, quasi-static start), the torque inputs, the
    outputs, then the mesh-nonlinearity parameters and settings, the Boolean mesh parameters, the
    loss parameters and the energy outputs (each group added after the variables before it, whose
    value references stay as they were)."""
    settings = (*PARAMETERS, solver_choice(solvers), TOLERANCE, *INITIAL_ANGLES, *INITIAL_SPEEDS, QUASI_STATIC)
    outputs = tuple(Var(name, "integer" if name in _INTEGER_OUTPUTS else "real", "output", d, unit=unit,
                        display_unit=du, index=i)
                    for i, (name, (d, unit, du)) in enumerate((n, _GEAR_OUTPUTS[n]) for n in
                                                              OUTPUT_NAMES + MESH_OUTPUT_NAMES + ENERGY_OUTPUT_NAMES))
    n = len(OUTPUT_NAMES + MESH_OUTPUT_NAMES)
    return check_table((*map(parameter_variable, settings), *TORQUES, *outputs[:n],
                        *map(parameter_variable, MESH_SETTINGS), *map(parameter_variable, LOSS_PARAMETERS),
                        *outputs[n:]))


def _gear_settings(values: dict) -> Settings:
    inputs = values["inputs"]
    qs = bool(values["start_quasi_static"])
    model = (tuple(values[p.name] for p in TRAIN_PARAMETERS), values["solver"], values["tolerance"],
             values["event_tolerance"], values["steps_per_mesh_cycle"])
    initial = (tuple(values[p.name] for p in INITIAL_ANGLES), tuple(values[p.name] for p in INITIAL_SPEEDS),
               tuple(inputs) if qs else None)
    return Settings(model, initial)


def _gear_start(settings: Settings, t0: float):
    gear, solver, tolerance, event_tolerance, steps_per_mesh_cycle = settings.model
    theta0, omega0, qs_tau = settings.initial
    if qs_tau is not None and not all(map(math.isfinite, qs_tau)):
        raise ValueError("start_quasi_static = true needs finite initial torques; got "
                         + ", ".join(f"{v.name} = {float(t)!r}" for v, t in zip(TORQUES, qs_tau)))
    try:   # every value is in range (checked before): a failure here is numerical
        train = GearTrain(**dict(zip((p.name for p in TRAIN_PARAMETERS), gear)))
    except ValueError as e:
        raise ValueError(f"the parameter set is numerically unusable ({e}); check the magnitudes "
                         "of J_*, m_*, c_* and c_alpha_*") from None
    if not (np.all(np.isfinite(train.modal_omega2)) and np.all(np.isfinite(train.mode_shapes))):
        raise ValueError("the parameter set is numerically unusable (natural frequencies "
                         f"{train.natural_frequencies().tolist()!r} Hz)")
    if solver == "modal" and not train.is_proportional:
        k = train.c_alphas / train.stiffnesses
        raise ValueError(
            "solver = 'modal' needs proportional coupling (alpha_1 == alpha_2 and c_alpha_1/c_1 == "
            f"c_alpha_2/c_2), got alpha_1 = {train.alpha_1!r}, alpha_2 = {train.alpha_2!r}, c_alpha_1/c_1 = "
            f"{k[0]:.6g}, c_alpha_2/c_2 = {k[1]:.6g}; use solver = 'memory' for this parameter set")
    # the importer's process runs the steps' products on one BLAS thread from here on (a threaded BLAS
    # doubles the cost of a communication step; docs/fmu.md)
    one_blas_thread()
    stepper = make_stepper(train, solver, tolerance=tolerance, event_tolerance=event_tolerance,
                           steps_per_mesh_cycle=steps_per_mesh_cycle, theta0=theta0, omega0=omega0,
                           quasi_static_tau=None if qs_tau is None else np.array(qs_tau))
    energy = stepper.energy()    # all finite, or all NaN where the solver has no element energies
    if not (np.all(np.isfinite(stepper.outputs)) and (np.all(np.isfinite(energy)) or np.all(np.isnan(energy)))):
        raise ValueError("the initial state is not finite (initial conditions too large for this parameter set)")
    return stepper


def _gear_step(stepper, t: float, h: float, inputs: list) -> None:
    stepper.step(h, inputs)


def _gear_outputs(stepper, inputs: list) -> list:
    return stepper.outputs.tolist()


def _gear_mesh_outputs(stepper, inputs: list) -> list:
    return stepper.mesh_outputs(inputs)


def _gear_energy(stepper, inputs: list) -> list:
    return stepper.energy()


GEAR = ModelSpec(
    name="GearTransmission", description=GEAR_DESCRIPTION, variables=gear_variables(),
    settings=_gear_settings, start=_gear_start, step=_gear_step,
    outputs=_gear_outputs,
    feedthrough=False,                 # the outputs are states of the train
    stop_time=0.01,                    # s: a load step at 1 ms has rung out (modes at 5.6 and 10.5 kHz)
    step_size=1e-5,                    # s: ~10 samples per period of the fastest mode
    # computed when read: the mesh outputs (a co-simulation reads the angles and speeds every step, these
    # seldom), and the energy outputs (a quadratic form of the whole state: ~3x the linear step's cost;
    # NaN under the modal and reference solvers, which have no element energies)
    deferred=(Deferred(MESH_OUTPUT_NAMES, _gear_mesh_outputs), Deferred(ENERGY_OUTPUT_NAMES, _gear_energy)),
)
