"""The model specs DRIVE (DriveMotor) and LOAD (LoadMachine): one input, the shaft speed, one output,
the torque on that shaft. Nothing of the gear solvers is imported here."""
from __future__ import annotations

from ..model.machines import ElectricDrive, LoadTorque
from .spec import ModelSpec, Settings
from .variables import Var, parameter_variable

# =================================================================================================
# the machines: one input (the shaft speed), one output (the torque on that shaft)
# =================================================================================================
OMEGA = Var("omega", "real", "input", "angular speed of the shaft the machine sits on, positive in its "
            "running direction", unit="rad/s", start=0.0, display_unit="rpm", index=0)


def _machine_spec(name: str, description: str, cls, tau_text: str) -> ModelSpec:
    names = tuple(p.name for p in cls.parameters)

    def start(settings: Settings, t0: float):
        state = cls(**dict(zip(names, settings.model))).start()
        state.time = t0
        return state

    def step(state, t: float, h: float, inputs: list) -> None:
        state.advance(h, inputs[0])
        state.time = t + h             # the importer's clock, exactly

    return ModelSpec(
        name=name, description=description,
        variables=(*map(parameter_variable, cls.parameters), OMEGA,
                   Var("tau", "real", "output", tau_text, unit="N.m", index=0)),
        settings=lambda values: Settings(tuple(values[n] for n in names)),
        start=start, step=step, outputs=lambda state, inputs: [state.torque(inputs[0])],
        feedthrough=True, stop_time=0.1, step_size=1e-5)


DRIVE = _machine_spec(
    "DriveMotor",
    "Electric drive for the gear train: induction motor (Kloss characteristic) or DC shunt motor, optional PI "
    "speed controller, torque limit and torque lag; input shaft speed, output shaft torque. No inertia of its own: "
    "the rotor's moment of inertia belongs in J_1 of the gear FMU (the pinion shaft it drives)",
    ElectricDrive, "torque of the drive on its shaft, positive in the running direction (driving); the rotor's "
    "inertia is not in it (add it to the gear's J_1)")
LOAD = _machine_spec(
    "LoadMachine",
    "Driven machine for the gear train: constant, linear and quadratic speed-dependent resisting torque with a "
    "sine or impact (crusher) fluctuation; input shaft speed, output shaft torque (negative when resisting). No "
    "inertia of its own: the driven machine's moment of inertia belongs in J_4 of the gear FMU (the output shaft)",
    LoadTorque, "torque of the load on its shaft, positive in the running direction (a resisting load is negative); "
    "the load's inertia is not in it (add it to the gear's J_4)")
