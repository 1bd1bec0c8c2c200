"""Drive and driven machines for the gear train: an electric drive and a load machine.

Plain physics, no FMI (the companion FMUs ``DriveMotor.fmu`` and ``LoadMachine.fmu`` are thin
adapters over these classes, see the model specs ``DRIVE`` and ``LOAD`` in ``fracgear.fmi.machines``).
Both machines are *torque sources
driven by a shaft speed*: input ω (rad/s) of the shaft they sit on, output the torque τ (N·m)
they put on that shaft, positive in the shaft's running direction (the sign convention of
``GearTrain``: a driving torque is positive, a resisting one negative). Their rotor inertias are
not part of these models: add them to the inertia of the shaft they drive (``J_1`` for the
motor, ``J_4`` for the load) so that the gear model carries every inertia once.

:class:`ElectricDrive` (parameters :data:`DRIVE_PARAMETERS`)
    Steady-state torque–speed characteristic, ``characteristic`` = 1 for an induction motor on
    a fixed supply (Kloss's formula) or 2 for a DC shunt motor at constant voltage (a straight
    line), optionally replaced by a PI speed controller (``speed_control``; an inverter-fed or
    converter-fed drive whose controller demands the torque). The demand is limited to
    ±``T_max`` (current limit) and the shaft torque follows it with the first-order lag ``T_e``
    (current loop / electromagnetic time constant; 0 = instantaneous).

    Kloss:  T(s) = 2·T_b·s·s_b / (s² + s_b²),   s = (ω_0 − ω)/ω_0   (slip; s < 0: generator)
    DC:     T(ω) = T_stall·(1 − ω/ω_0)
    PI:     T* = K_p·e + z,  z' = K_i·e,  e = ω_ref − ω   (z is held while T* is at the limit
            and e would drive it further: conditional integration, no wind-up)
    lag:    T_e·τ' + τ = clip(T*, −T_max, T_max)

    With the shaft speed held over a step (co-simulation), the characteristic demand is constant
    and the PI demand piecewise linear in time (at most three pieces: at the limit, linear, at
    the limit), so :meth:`DriveState.advance` advances the lag and the integrator *exactly*; the
    result does not depend on how a step is subdivided.

:class:`LoadTorque` (parameters :data:`LOAD_PARAMETERS`)
    A resisting torque with a constant part, a speed-dependent part and a periodic fluctuation:

    τ(t, ω) = −[(T_mean + T_fl(t))·sat(ω/ω_s) + k_lin·ω + k_quad·ω·|ω|]

    where sat(x) = max(−1, min(1, x)) regularises the sign of the speed-independent part near
    standstill (ω_s = ``omega_smooth``) and T_fl is 0 (``fluctuation`` = 0), a sine
    T_fl·sin(2π f (t − t_0)) (1), or a train of half-sine impacts of height T_fluct and duration
    ``impact_duration`` at the rate f (2; a crusher's or a mill's bites), all from t_0 =
    ``t_fluct_start`` on. The load is memoryless; both fluctuation shapes are continuous in time.

Every parameter is validated (``ValueError`` naming the parameter, the value and the valid
range), using the same :class:`fracgear.parameters.Parameter` metadata as the gear train; the Boolean
switch ``speed_control`` has its own small :class:`Switch` record.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..parameters import Parameter, ParameterRecord, Switch, with_parameter_fields

__all__ = ["Switch", "DRIVE_PARAMETERS", "LOAD_PARAMETERS", "ElectricDrive", "DriveState", "LoadTorque",
           "LoadState", "KLOSS", "DC_SHUNT", "NO_FLUCTUATION", "SINE", "IMPACTS"]

KLOSS, DC_SHUNT = 1, 2                 # ElectricDrive.characteristic
NO_FLUCTUATION, SINE, IMPACTS = 0, 1, 2   # LoadTorque.fluctuation

_INF = math.inf


def _real(name, default, unit, description, minimum=-_INF, maximum=_INF, min_inclusive=True, max_inclusive=True):
    if minimum == -_INF:
        min_inclusive = False            # "(-inf, inf)": any finite number
    return Parameter(name, default, unit, description, minimum=minimum, maximum=maximum,
                     min_inclusive=min_inclusive, max_inclusive=max_inclusive,
                     display_unit="rpm" if unit == "rad/s" else "")


_POS = dict(minimum=0.0, min_inclusive=False)
_NONNEG = dict(minimum=0.0, min_inclusive=True)

# Defaults: a 4-pole 50 Hz induction motor of about 15 kW (T_n ≈ 100 N·m at 1430 rpm, the Table 1
# pinion torque), breakdown torque 2.5 T_n at 12 % slip; PI gains for the Table 1 train alone
# (equivalent inertia on the pinion ≈ 4.4e-3 kg·m²: crossover K_p/J ≈ 340 rad/s, integral corner
# K_i/K_p ≈ 170 rad/s; a start from rest to 150 rad/s against the default load settles in ~30 ms).
DRIVE_PARAMETERS: tuple = (
    Parameter("characteristic", KLOSS, "",
              "torque-speed characteristic without speed control: 1 = induction motor on a fixed supply "
              "(Kloss formula), 2 = DC shunt motor at constant voltage (straight line)",
              minimum=1, maximum=2, min_inclusive=True, integer=True),
    _real("omega_0", 2 * math.pi * 50 / 2, "rad/s",
          "synchronous speed (characteristic 1) or no-load speed (characteristic 2)", **_POS),
    _real("T_breakdown", 250.0, "N.m", "breakdown (pull-out) torque of the Kloss characteristic", **_POS),
    _real("s_breakdown", 0.12, "1", "breakdown slip of the Kloss characteristic", minimum=0.0, maximum=1.0,
          min_inclusive=False),
    _real("T_stall", 2200.0, "N.m", "stall torque of the DC shunt characteristic (at zero speed, full voltage)",
          **_POS),
    _real("T_max", 250.0, "N.m", "torque limit of the drive (current limit): the demand of the characteristic "
          "or of the speed controller is clipped to +-T_max", **_POS),
    Switch("speed_control", False, "a PI speed controller demands the torque (inverter- or converter-fed "
           "drive); the characteristic is then not used"),
    _real("omega_ref", 150.0, "rad/s", "speed reference of the PI speed controller"),
    _real("K_p", 1.5, "N.m.s/rad", "proportional gain of the PI speed controller", **_NONNEG),
    _real("K_i", 250.0, "N.m/rad", "integral gain of the PI speed controller (torque per radian of "
          "accumulated speed error)", **_NONNEG),
    _real("T_e", 1e-3, "s", "time constant of the torque build-up (current loop / electromagnetic lag); "
          "0 = the torque follows the demand instantaneously", **_NONNEG),
    _real("tau_0", 0.0, "N.m", "initial shaft torque (state of the torque lag; unused when T_e = 0)"),
    _real("tau_i_0", 0.0, "N.m", "initial integral part z of the speed controller's torque demand "
          "(e.g. the expected load torque for a start in steady state)"),
)

# Defaults: a crusher-like load on the output shaft of the Table 1 train (nominal speed
# ≈ 150/5.42 ≈ 27.7 rad/s): about 490 N·m mean resisting torque at that speed, 20 bites per
# second of 100 N·m and 5 ms each.
LOAD_PARAMETERS: tuple = (
    _real("T_mean", 300.0, "N.m", "constant (speed-independent) part of the resisting torque", **_NONNEG),
    _real("k_linear", 0.0, "N.m.s/rad", "coefficient of the resisting torque proportional to the speed "
          "(viscous part)", **_NONNEG),
    _real("k_quadratic", 0.25, "N.m.s2/rad2", "coefficient of the resisting torque proportional to the "
          "square of the speed (fan or pump part)", **_NONNEG),
    _real("omega_smooth", 1.0, "rad/s", "speed below which the constant and fluctuating parts fade out "
          "linearly (regularised sign of the speed at standstill)", **_POS),
    Parameter("fluctuation", IMPACTS, "", "periodic fluctuation of the resisting torque: 0 = none, "
              "1 = sine, 2 = half-sine impacts (crusher bites)", minimum=0, maximum=2, min_inclusive=True,
              integer=True),
    _real("T_fluct", 100.0, "N.m", "amplitude of the sine or height of the impacts", **_NONNEG),
    _real("f_fluct", 20.0, "Hz", "frequency of the sine or rate of the impacts", **_POS),
    _real("impact_duration", 5e-3, "s", "duration of one half-sine impact (at most 1/f_fluct)", **_POS),
    _real("t_fluct_start", 0.0, "s", "time at which the fluctuation starts (phase origin)", **_NONNEG),
)

def _finite(name, x, unit):
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{name} = {x!r} must be a finite number ({unit})")
    return x


def _clip(x, lim):
    return lim if x > lim else (-lim if x < -lim else x)


# =================================================================================================
# the drive
# =================================================================================================
@dataclass(frozen=True)
@with_parameter_fields(DRIVE_PARAMETERS)
class ElectricDrive(ParameterRecord):
    """Electric drive: torque–speed characteristic or PI speed control, current limit, torque lag.

    One field per entry of :data:`DRIVE_PARAMETERS`; immutable and validated like ``GearTrain``.
    ``start()`` gives the time-stepping state.
    """


    # --- steady-state laws --------------------------------------------------------------------
    def characteristic_torque(self, omega: float) -> float:
        """Torque of the open-loop characteristic at shaft speed omega (not clipped)."""
        if self.characteristic == KLOSS:
            s = (self.omega_0 - omega) / self.omega_0
            sb = self.s_breakdown
            return 2.0 * self.T_breakdown * s * sb / (s * s + sb * sb)
        return self.T_stall * (1.0 - omega / self.omega_0)

    def steady_torque(self, omega: float) -> float:
        """Torque the drive settles to at constant speed omega without speed control (clipped)."""
        return _clip(self.characteristic_torque(omega), self.T_max)

    def nominal_slip_speed(self, torque: float) -> float:
        """Speed at which the Kloss characteristic gives `torque` (0 < torque < T_breakdown), stable branch."""
        if self.characteristic != KLOSS:
            return self.omega_0 * (1.0 - torque / self.T_stall)
        q = self.T_breakdown / torque
        s = self.s_breakdown * (q - math.sqrt(q * q - 1.0))
        return self.omega_0 * (1.0 - s)

    def start(self) -> DriveState:
        """Time-stepping state at t = 0: torque tau_0, controller integral tau_i_0."""
        return DriveState(self)


class DriveState:
    """State of an ElectricDrive: torque τ (lag state), controller integral z, time.

    ``advance(h, omega)`` advances by h with the shaft speed held at omega (exact for that hold);
    ``torque(omega)`` is the output at the current time for the current speed (it depends on the
    speed only through the demand when ``T_e`` = 0, i.e. direct feed-through).
    """

    def __init__(self, drive: ElectricDrive):
        if not isinstance(drive, ElectricDrive):
            raise TypeError("drive must be a fracgear.model.machines.ElectricDrive")
        self.drive = drive
        self.time = 0.0
        self.tau = float(drive.tau_0)        # lag state (N.m)
        self.z = float(drive.tau_i_0)        # integral part of the PI demand (N.m)

    # demand at the current state
    def demand(self, omega: float) -> float:
        d = self.drive
        if d.speed_control:
            return _clip(d.K_p * (d.omega_ref - omega) + self.z, d.T_max)
        return d.steady_torque(omega)

    def torque(self, omega: float) -> float:
        return self.tau if self.drive.T_e > 0.0 else self.demand(omega)

    def _segments(self, h, omega):
        """Demand over [0, h] as pieces (duration, a, b): demand(s) = a + b·s; returns (pieces, z_end)."""
        d = self.drive
        z = self.z
        if not d.speed_control:
            return [(h, d.steady_torque(omega), 0.0)], z
        e = d.omega_ref - omega
        lim = d.T_max
        u = d.K_p * e + z
        slope = d.K_i * e
        if slope == 0.0:
            return [(h, _clip(u, lim), 0.0)], z
        pieces, rem = [], h
        if (u >= lim and slope > 0.0) or (u <= -lim and slope < 0.0):
            return [(h, _clip(u, lim), 0.0)], z               # at the limit, integrator held
        if u > lim or u < -lim:                                # beyond the limit, coming back
            edge = lim if u > lim else -lim
            t1 = (edge - u) / slope
            if t1 >= rem:
                return [(rem, edge, 0.0)], z + slope * rem
            pieces.append((t1, edge, 0.0))
            z += slope * t1
            rem -= t1
            u = edge
        edge = lim if slope > 0.0 else -lim
        t2 = (edge - u) / slope
        if t2 >= rem:
            pieces.append((rem, u, slope))
            return pieces, z + slope * rem
        pieces.append((t2, u, slope))
        z += slope * t2
        pieces.append((rem - t2, edge, 0.0))                   # reached the limit: held there
        return pieces, z

    def advance(self, h: float, omega: float) -> None:
        """Advance by h (s) with the shaft speed held at omega (rad/s); ValueError leaves the state."""
        h = float(h)
        if not 0.0 < h < math.inf:
            raise ValueError(f"step size h = {h!r} is out of range; valid range (0, inf) s")
        omega = _finite("omega", omega, "rad/s")
        pieces, z = self._segments(h, omega)
        te = self.drive.T_e
        tau = self.tau
        for dt, a, b in pieces:
            if te > 0.0:
                # T_e τ' + τ = a + b s  →  τ(dt) = τ0 + (τ0 − a + b T_e)(e^{−dt/T_e} − 1) + b dt
                tau = tau + (tau - a + b * te) * math.expm1(-dt / te) + b * dt
            else:
                tau = a + b * dt
        self.tau = tau
        self.z = z
        self.time += h

    # --- state --------------------------------------------------------------------------------
    def get_state(self) -> dict:
        return {"parameters": self.drive.as_dict(), "time": self.time, "tau": self.tau, "z": self.z}

    def set_state(self, state: dict) -> None:
        if state.get("parameters") != self.drive.as_dict():
            raise ValueError("the state was saved by an ElectricDrive with different parameters")
        time, tau, z = float(state["time"]), float(state["tau"]), float(state["z"])
        self.time, self.tau, self.z = time, tau, z


# =================================================================================================
# the load
# =================================================================================================
@dataclass(frozen=True)
@with_parameter_fields(LOAD_PARAMETERS)
class LoadTorque(ParameterRecord):
    """Driven machine: constant + speed-dependent resisting torque with a periodic fluctuation.

    One field per entry of :data:`LOAD_PARAMETERS`; ``start()`` gives the time keeping state.
    """

    def __post_init__(self):
        super().__post_init__()
        if self.fluctuation == IMPACTS and self.impact_duration * self.f_fluct > 1.0 + 1e-12:
            raise ValueError(f"impact_duration = {self.impact_duration!r} is out of range; valid range "
                             f"(0, 1/f_fluct] = (0, {1.0 / self.f_fluct:g}] s (impacts may not overlap)")

    def fluctuation_torque(self, t: float) -> float:
        """T_fl(t) (N·m, resisting when positive)."""
        if self.fluctuation == NO_FLUCTUATION or self.T_fluct == 0.0 or t < self.t_fluct_start:
            return 0.0
        x = (t - self.t_fluct_start) * self.f_fluct          # periods since the start
        if self.fluctuation == SINE:
            return self.T_fluct * math.sin(2.0 * math.pi * x)
        phase = (x - math.floor(x)) / self.f_fluct            # time since the last impact began
        if phase >= self.impact_duration:
            return 0.0
        return self.T_fluct * math.sin(math.pi * phase / self.impact_duration)

    def resisting_torque(self, t: float, omega: float) -> float:
        """Magnitude-like resisting torque R(t, ω) (N·m); the shaft torque is −R."""
        sat = omega / self.omega_smooth
        sat = 1.0 if sat > 1.0 else (-1.0 if sat < -1.0 else sat)
        return ((self.T_mean + self.fluctuation_torque(t)) * sat + self.k_linear * omega
                + self.k_quadratic * omega * abs(omega))

    def torque(self, t: float, omega: float) -> float:
        """Torque on the shaft (N·m), negative when it resists a positive speed."""
        return -self.resisting_torque(t, omega)

    def steady_speed_torque(self, omega: float) -> float:
        """Mean resisting torque at constant speed omega (the fluctuation averaged out for the sine)."""
        mean_fl = 0.0
        if self.fluctuation == IMPACTS:
            mean_fl = self.T_fluct * 2.0 / math.pi * self.impact_duration * self.f_fluct
        sat = max(-1.0, min(1.0, omega / self.omega_smooth))
        return (self.T_mean + mean_fl) * sat + self.k_linear * omega + self.k_quadratic * omega * abs(omega)

    def start(self) -> LoadState:
        return LoadState(self)


class LoadState:
    """Time keeping for a LoadTorque (the load has no other state): advance(h, omega), torque(omega)."""

    def __init__(self, load: LoadTorque):
        if not isinstance(load, LoadTorque):
            raise TypeError("load must be a fracgear.model.machines.LoadTorque")
        self.load = load
        self.time = 0.0

    def torque(self, omega: float) -> float:
        return self.load.torque(self.time, omega)

    def advance(self, h: float, omega: float) -> None:
        """Advance by h (s); omega (rad/s) must be finite (the load has no state besides the time)."""
        h = float(h)
        if not 0.0 < h < math.inf:
            raise ValueError(f"step size h = {h!r} is out of range; valid range (0, inf) s")
        _finite("omega", omega, "rad/s")
        self.time += h

    def get_state(self) -> dict:
        return {"parameters": self.load.as_dict(), "time": self.time}

    def set_state(self, state: dict) -> None:
        if state.get("parameters") != self.load.as_dict():
            raise ValueError("the state was saved by a LoadTorque with different parameters")
        self.time = float(state["time"])
