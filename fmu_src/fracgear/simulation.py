"""`simulate`: run a stepper over a uniform time grid and collect the outputs."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .model.mesh import dynamic_factors, mesh_frequencies
from .model.train import GearTrain
from .solvers import make_stepper
from .solvers.linalg import one_blas_thread
from .solvers.settings import EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE, TOLERANCE


@dataclass
class Result:
    """Outputs on the time grid, t = 0 included. Units: s, rad, rad/s, m, N, Hz, 1."""

    time: np.ndarray    # (N,)
    theta: np.ndarray   # (N, 3): θ_in, θ_mid, θ_out
    omega: np.ndarray   # (N, 3): ω_in, ω_mid, ω_out
    delta: np.ndarray   # (N, 2): mesh deflections δ_1, δ_2 along the line of action
    force: np.ndarray   # (N, 2): tooth forces F_i (linear mesh: c_i δ_i + cα_i D^α_i δ_i)
    torque: np.ndarray  # (N, 3): torques applied over [t_k, t_k+1) (last row repeats)
    solver: str
    # the mesh outputs of `Stepper.mesh_outputs` (the FMUs' contact_i, mesh_frequency_i, dynamic_factor_i)
    contact: np.ndarray         # (N, 2) int: 1 front flanks in contact, 0 separated, −1 back flanks
    mesh_frequency: np.ndarray  # (N, 2): z_1|ω_in|/2π, z_3|ω_mid|/2π (Hz)
    dynamic_factor: np.ndarray  # (N, 2): F_i / F_static,i of the torques of the step just taken (row 0: of torque[0])
    # the energy outputs of `Stepper.energy` (docs/model.md, "Losses and the energy account"); nan for the
    # modal and reference solvers; None unless the run asked for them (energy=True)
    heat_flow: np.ndarray | None          # (N,): power dissipated (W)
    energy_dissipated: np.ndarray | None  # (N,): energy dissipated since t = 0 (J)
    energy_stored: np.ndarray | None      # (N,): kinetic, elastic and kernel-state energy (J)


_BLOCK = 4096   # steps per `Stepper.run` call: the progress bar's granularity


def _torque_samples(name, value, time):
    """Torque values held over each step: constant, callable of t, or array on the output grid."""
    n = len(time)
    if callable(value):
        out = np.array([float(value(t)) for t in time])
    else:
        out = np.asarray(value, dtype=float)
        if out.ndim == 0:
            out = np.full(n, float(out))
        elif out.shape != (n,):
            raise ValueError(f"{name}: an array of torques must have one value per output time ({n}), "
                             f"got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: torques must be finite")
    return out


def step_count(t_end: float, step: float) -> int:
    """Number of steps of `step` (s) to t_end (s); ValueError unless t_end is a whole multiple of step."""
    t_end, step = float(t_end), float(step)
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step = {step!r} is out of range; valid range (0, inf) s")
    if not (math.isfinite(t_end) and t_end >= 0):
        raise ValueError(f"t_end = {t_end!r} is out of range; valid range [0, inf) s")
    n = int(round(t_end / step))
    if not math.isclose(n * step, t_end, rel_tol=1e-9, abs_tol=1e-15):
        raise ValueError(f"t_end = {t_end!r} must be a whole multiple of step = {step!r}")
    return n


def simulate(train: GearTrain, t_end: float, step: float, tau_in=0.0, tau_mid=0.0, tau_out=0.0,
             solver: str = "memory", *, tolerance: float = TOLERANCE.default,
             event_tolerance: float = EVENT_TOLERANCE.default,
             steps_per_mesh_cycle: int = STEPS_PER_MESH_CYCLE.default, theta0=(0.0, 0.0, 0.0),
             omega0=(0.0, 0.0, 0.0), quasi_static: bool = False, progress: bool = False,
             energy: bool = False) -> Result:
    """Simulate the train from t = 0 to t_end with output and torque-hold step `step`.

    Torques (N·m) may be constants, callables of t, or arrays on the output grid; the value at
    t_k is held over [t_k, t_k + step). quasi_static starts in the quasi-static state of the
    torques at t = 0. event_tolerance (s) and steps_per_mesh_cycle set the memory solver for a
    nonlinear mesh (`solvers.contact.ContactStepper`); they are checked for every train, so that a bad
    value is refused before it matters. progress shows a tqdm progress bar. energy=True adds the energy
    outputs (heat_flow, energy_dissipated, energy_stored; None without), which cost about as much as the
    linear path's steps themselves (a quadratic form of the whole state per row): on demand, as the
    FMUs compute them only when read.
    """
    event_tolerance = EVENT_TOLERANCE.check(event_tolerance)
    steps_per_mesh_cycle = STEPS_PER_MESH_CYCLE.check(steps_per_mesh_cycle)
    n = step_count(t_end, step)
    time = np.arange(n + 1) * float(step)
    torque = np.column_stack([_torque_samples(k, v, time)
                              for k, v in (("tau_in", tau_in), ("tau_mid", tau_mid), ("tau_out", tau_out))])
    stepper = make_stepper(train, solver, tolerance=tolerance, event_tolerance=event_tolerance,
                           steps_per_mesh_cycle=steps_per_mesh_cycle, theta0=theta0, omega0=omega0,
                           quasi_static_tau=torque[0] if quasi_static else None)
    out = np.empty((n + 1, 10))
    contact = np.empty((n + 1, 2), dtype=int)
    rows = np.empty((n + 1, 3)) if energy else None
    out[0] = stepper.outputs
    contact[0] = stepper.contact_state()
    if energy:
        rows[0] = stepper.energy()
    # the run in blocks of steps (`Stepper.run`), the progress bar advanced per block
    blocks = range(1, n + 1, _BLOCK)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, desc=f"fracgear {solver}", unit="step")
    with one_blas_thread():   # once per run: the steps' products on one BLAS thread
        for k in blocks:
            end = min(k + _BLOCK, n + 1)
            out[k:end], contact[k:end], block = stepper.run(step, torque[k - 1:end - 1], energy)
            if energy:
                rows[k:end] = block
            if bar is not None:
                bar.update(end - k)
    if bar is not None:
        bar.close()
    frequency, factor = _mesh_rows(stepper, out, torque)
    return Result(time, out[:, 0:3], out[:, 3:6], out[:, 6:8], out[:, 8:10], torque, solver,
                  contact, frequency, factor, *(rows.T if energy else (None, None, None)))


def _mesh_rows(stepper, out, torque):
    """Mesh frequencies and dynamic factors of every output row, as `Stepper.mesh_outputs` gives
    them step by step (the same operations, so the same bits), at a fraction of the per-step cost:
    row k refers to the torques held over the step that ended there, row 0 to those at t = 0."""
    with np.errstate(over="ignore", invalid="ignore"):   # torques near the float range, as mesh_outputs
        frequency = mesh_frequencies(stepper.train, out[:, 3:6].T).T
        held = np.vstack([torque[:1], torque[:-1]])
        # the static forces of each run of equal torque rows, repeated over the run
        first = np.flatnonzero(np.r_[True, np.any(held[1:] != held[:-1], axis=1)])
        static = np.array([stepper.static_forces(row) for row in held[first].tolist()])
        static = static[np.repeat(np.arange(len(first)), np.diff(np.r_[first, len(held)]))]
        factor = dynamic_factors(out[:, 8:10], static)
    return frequency, factor
