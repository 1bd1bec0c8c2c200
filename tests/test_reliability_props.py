"""Property-based reliability tests (hypothesis) over random valid parameter sets and torque
histories, on the library steppers and on the FMU slave classes run in-process (the code of
fracgear.fmi without the pythonfmu C++ bridge, which the other test_reliability_* files cover):

- the outputs stay finite;
- the memory and the modal solver agree where both apply (proportional coupling);
- a run split by a state save/restore (library state, FMU state through bytes into a fresh
  instance) equals the unsplit run bit for bit;
- invalid parameter values never raise out of the slave: they are rejected with a message naming
  the parameter, the value and the valid range;
- arbitrary (also non-finite or huge) torques: every step either runs with finite outputs or is
  rejected with the state unchanged.

The examples are derandomised (the same every run, so the suite is deterministic); set
FRACGEAR_HYPOTHESIS_RANDOM=1 to explore new ones (and FRACGEAR_HYPOTHESIS_EXAMPLES=n for more).
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from GearTransmission import GearTransmission           # the FMI 2.0 slave class (fmu_src/, installed)
from GearTransmission_fmi3 import GearTransmission_fmi3

import fracgear
from fracgear.fmi import GEAR
from fracgear.fmi.slave import InvalidParameters, Lifecycle
from fracgear.fmi.state_codec import state_from_bytes, state_to_bytes
from fracgear.steppers import OUTPUT_NAMES, make_stepper
from fracgear.train import PARAMETER_BY_NAME, PARAMETERS

RANDOM = bool(os.environ.get("FRACGEAR_HYPOTHESIS_RANDOM"))
EXAMPLES = int(os.environ.get("FRACGEAR_HYPOTHESIS_EXAMPLES", "0"))


def _settings(n):
    return settings(max_examples=EXAMPLES or n, deadline=None, derandomize=not RANDOM, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# --- strategies ----------------------------------------------------------------------------------
def log_uniform(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0 ** e)


@st.composite
def gear_parameters(draw, proportional=False):
    """A physically plausible valid parameter set (a few decades around Table 1)."""
    p = {f"J_{i}": draw(log_uniform(2e-5, 5e-2)) for i in range(1, 5)}
    p.update({f"z_{i}": draw(st.integers(12, 120)) for i in range(1, 5)})
    p["m_12"], p["m_34"] = draw(log_uniform(5e-4, 5e-3)), draw(log_uniform(5e-4, 5e-3))
    p["pressure_angle"] = draw(st.floats(0.25, 0.45))
    p["c_1"], p["c_2"] = draw(log_uniform(1e8, 1e10)), draw(log_uniform(1e8, 1e10))
    p["alpha_1"] = draw(st.floats(0.0, 1.0))
    p["c_alpha_1"] = draw(st.one_of(st.just(0.0), log_uniform(1e3, 1e7)))
    if proportional:
        p["alpha_2"] = p["alpha_1"]
        p["c_alpha_2"] = p["c_alpha_1"] * p["c_2"] / p["c_1"]
    else:
        p["alpha_2"] = draw(st.floats(0.0, 1.0))
        p["c_alpha_2"] = draw(st.one_of(st.just(0.0), log_uniform(1e3, 1e7)))
    return p


torque = st.floats(-2000.0, 2000.0)
STEPS = (1e-6, 1e-5, 4e-5)


@st.composite
def histories(draw, min_size=3, max_size=20, constant_step=False):
    """[(h, (tau_in, tau_mid, tau_out)), ...]: step sizes from a small set, torques held per step."""
    n = draw(st.integers(min_size, max_size))
    h0 = draw(st.sampled_from(STEPS))
    out = []
    for _ in range(n):
        h = h0 if constant_step else draw(st.sampled_from(STEPS))
        out.append((h, (draw(torque), draw(st.one_of(st.just(0.0), torque)), draw(torque))))
    return out


def run_stepper(stepper, history):
    rows = []
    for h, tau in history:
        stepper.step(h, tau)
        rows.append(stepper.outputs.copy())
    return np.array(rows)


# --- library -------------------------------------------------------------------------------------
@_settings(30)
@given(params=gear_parameters(), history=histories())
def test_memory_solver_outputs_are_finite(params, history):
    st_ = make_stepper(fracgear.GearTrain(**params), "memory")
    out = run_stepper(st_, history)
    assert np.all(np.isfinite(out))


@_settings(20)
@given(params=gear_parameters(proportional=True), history=histories(max_size=12))
def test_memory_and_modal_solvers_agree(params, history):
    train = fracgear.GearTrain(**params)
    assume(train.is_proportional)
    modal = run_stepper(make_stepper(train, "modal"), history)
    memory = run_stepper(make_stepper(train, "memory", tolerance=1e-9), history)
    # errors relative to the largest value of the quantity (angles, speeds, deflections, forces):
    # a shaft that has hardly moved yet is a difference of large modal terms in the modal solver
    err = {}
    for group in (slice(0, 3), slice(3, 6), slice(6, 8), slice(8, 10)):
        scale = np.max(np.abs(modal[:, group]))
        for k, name in enumerate(OUTPUT_NAMES[group]):
            col = group.start + k
            err[name] = np.max(np.abs(memory[:, col] - modal[:, col])) / scale if scale > 0 else 0.0
    assert max(err.values()) <= 1e-6, err


@pytest.mark.parametrize("solver", ["memory", "modal", "reference"])
@_settings(12)
@given(data=st.data())
def test_split_run_equals_unsplit_run_library(solver, data):
    params = data.draw(gear_parameters(proportional=solver == "modal"))
    history = data.draw(histories(min_size=4, max_size=14, constant_step=solver == "reference"))
    cut = data.draw(st.integers(1, len(history) - 1))
    train = fracgear.GearTrain(**params)
    assume(solver != "modal" or train.is_proportional)
    whole = run_stepper(make_stepper(train, solver), history)
    a = make_stepper(train, solver)
    first = run_stepper(a, history[:cut])
    state = a.get_state()
    a.step(1e-5 if solver != "reference" else history[0][0], (1e4, 0.0, 0.0))   # disturb, then roll back
    b = make_stepper(fracgear.GearTrain(**params), solver)                     # a fresh one too
    b.set_state(state)
    a.set_state(state)
    assert np.array_equal(np.vstack([first, run_stepper(a, history[cut:])]), whole)
    assert np.array_equal(np.vstack([first, run_stepper(b, history[cut:])]), whole)


def test_library_rejects_states_of_other_parameters_solver_or_tolerance():
    train = fracgear.GearTrain()
    a = make_stepper(train, "memory", tolerance=1e-6)
    a.step(1e-5, (100.0, 0.0, -258.4))
    state = a.get_state()
    for other in (make_stepper(fracgear.GearTrain(J_1=0.002), "memory"),
                  make_stepper(train, "memory", tolerance=1.2e-6),   # same number of kernel nodes
                  make_stepper(train, "reference")):
        before = other.outputs.copy()
        with pytest.raises(ValueError, match="different solver or different parameters"):
            other.set_state(state)
        assert np.array_equal(other.outputs, before)


# --- the slave classes in-process ----------------------------------------------------------------
SLAVES = {"fmi2": GearTransmission, "fmi3": GearTransmission_fmi3}


class Slave:
    """Drive a slave class directly, like the pythonfmu bridge does (names instead of vrs)."""

    def __init__(self, kind, **values):
        self.g = g = SLAVES[kind](instance_name="prop", resources=None)
        self.kind = kind
        self.t = 0.0
        g.setup_experiment(0.0)
        g.enter_initialization_mode()
        self.set(**values)
        try:
            g.exit_initialization_mode()
        except InvalidParameters:         # FMI 2.0: pythonfmu reports it as fmi2Fatal
            assert kind == "fmi2" and g.lifecycle is Lifecycle.INVALID

    def set(self, **values):
        self.g.set_values(**values)

    def outputs(self):
        return np.array(self.g.values(OUTPUT_NAMES))

    def step(self, h, tau=None):
        if tau is not None:
            self.set(tau_in=tau[0], tau_mid=tau[1], tau_out=tau[2])
        r = self.g.do_step(self.t, h)
        ok = r is True or getattr(r, "status", None) == 0
        if ok:
            self.t += h
        return ok

    def messages(self, level=2):
        return [m.msg for m in self.g.log_queue if int(m.status) >= level]

    def run(self, history):
        rows = []
        for h, tau in history:
            assert self.step(h, tau), self.messages()
            rows.append(self.outputs())
        return np.array(rows)


@pytest.mark.parametrize("kind", sorted(SLAVES))
@_settings(12)
@given(data=st.data())
def test_split_run_equals_unsplit_run_through_serialised_fmu_state(kind, data):
    params = data.draw(gear_parameters())
    history = data.draw(histories(min_size=4, max_size=14))
    cut = data.draw(st.integers(1, len(history) - 1))
    qs = data.draw(st.booleans())
    values = dict(params, start_quasi_static=qs, tau_in=history[0][1][0], tau_out=history[0][1][2],
                  tolerance=data.draw(st.sampled_from([1e-6, 1e-8])))
    whole = Slave(kind, **values).run(history)
    a = Slave(kind, **values)
    first = a.run(history[:cut])
    data_bytes = state_to_bytes(a.g.get_fmu_state())
    b = Slave(kind)                                    # a fresh instance with the default parameters
    b.g.set_fmu_state(state_from_bytes(data_bytes))
    b.t = a.t
    assert not b.messages(), b.messages()
    assert np.array_equal(np.vstack([first, b.run(history[cut:])]), whole)
    assert np.all(np.isfinite(whole))


def _invalid_values(p):
    """Invalid values of one gear parameter."""
    bad = [math.nan, math.inf, -math.inf]
    if p.integer:
        return st.integers(-1000, 0)
    lo = st.floats(-1e30, p.minimum, exclude_max=p.min_inclusive, allow_nan=False) if math.isfinite(p.minimum) else st.nothing()
    hi = st.floats(p.maximum, 1e30, exclude_min=p.max_inclusive, allow_nan=False) if math.isfinite(p.maximum) else st.nothing()
    return st.one_of(st.sampled_from(bad), lo, hi)


@pytest.mark.parametrize("kind", sorted(SLAVES))
@_settings(40)
@given(data=st.data())
def test_invalid_parameter_values_are_rejected_with_name_value_and_range(kind, data):
    p = data.draw(st.sampled_from(PARAMETERS))
    value = data.draw(_invalid_values(p))
    s = Slave(kind, **{p.name: value})
    errors = s.messages(3)
    line = next(m for m in errors if m.startswith("invalid parameters:"))
    assert p.name in line and repr(value) in line and p.range_text() in line, line
    assert not s.step(1e-5)
    assert np.all(np.isfinite(s.outputs()))


@pytest.mark.parametrize("kind", sorted(SLAVES))
@_settings(40)
@given(params=gear_parameters(),
       taus=st.lists(st.tuples(*[st.one_of(torque, st.floats(allow_nan=True, allow_infinity=True))] * 3),
                     min_size=1, max_size=12))
def test_any_torque_runs_finite_or_is_rejected_with_the_state_unchanged(kind, params, taus):
    s = Slave(kind, **params)
    for tau in taus:
        before = s.outputs()
        ok = s.step(1e-5, tau)
        out = s.outputs()
        assert np.all(np.isfinite(out)), (tau, out)
        if not ok:
            assert np.array_equal(out, before)
            assert s.g.lifecycle is Lifecycle.STEPPING, s.messages()   # a rejected step, not the error state
        else:
            assert all(math.isfinite(x) for x in tau)
        del s.g.log_queue[:]
    # a sane torque: steps, unless accepted huge torques left a state that now overflows (rejected,
    # state unchanged: the importer must roll back)
    before = s.outputs()
    if not s.step(1e-5, (100.0, 0.0, -258.4)):
        assert s.g.lifecycle is Lifecycle.STEPPING and np.array_equal(s.outputs(), before)
        assert np.max(np.abs(before)) > 1e90, before


@pytest.mark.parametrize("kind", sorted(SLAVES))
def test_boundary_values_are_valid(kind):
    """The inclusive ends of the ranges are accepted (and the exclusive ones rejected above)."""
    for values in ({"alpha_1": 0.0, "alpha_2": 1.0}, {"c_alpha_1": 0.0, "c_alpha_2": 0.0},
                   {"alpha_1": 1.0, "alpha_2": 0.0, "tolerance": 1e-12}, {"tolerance": 1e-2},
                   {"z_1": 1, "z_2": 1, "z_3": 1, "z_4": 1}, {"pressure_angle": 1e-6},
                   {"pressure_angle": math.pi / 2 - 1e-6}):
        s = Slave(kind, **values)
        assert not s.messages(2), (values, s.messages(2))
        assert s.step(1e-5, (100.0, 0.0, -258.4)), (values, s.messages())
        assert np.all(np.isfinite(s.outputs()))


@pytest.mark.parametrize("kind", sorted(SLAVES))
def test_a_step_that_breaks_the_solver_keeps_the_last_good_outputs(kind, monkeypatch):
    """The error-state path of doStep (no rollback copy: a normal-sized step gave non-finite
    outputs): the outputs read afterwards are those of the last good step, also when that step's
    outputs had not been read yet."""
    s, twin = Slave(kind), Slave(kind)
    for x in (s, twin):
        x.step(1e-5, (100.0, 0.0, -258.4))
    good = twin.outputs()
    st_ = s.g.model_state

    def broken(h, tau):
        st_.outputs[:] = math.nan
    monkeypatch.setattr(st_, "step", broken)
    assert not s.step(1e-5)
    assert np.array_equal(s.outputs(), good)
    assert s.g.lifecycle is Lifecycle.ERROR and "non-finite outputs" in s.g.reason
    assert not s.step(1e-5)                           # error state
    assert np.array_equal(s.outputs(), good)


@pytest.mark.parametrize("kind", sorted(SLAVES))
def test_a_library_refusal_at_start_takes_the_invalid_parameter_path(kind, monkeypatch):
    """A ValueError the library raises when the stepper is built (e.g. an initial state the linear
    model cannot mean) is reported like an invalid parameter, its message passed through whole."""
    import fracgear.fmi.models as models
    msg = "omega_in_0 = 1e+30 is out of range; valid range [-1e+06, 1e+06] rad/s (test refusal)"

    def refuse(*args, **kwargs):
        raise ValueError(msg)
    monkeypatch.setattr(models, "make_stepper", refuse)
    s = Slave(kind, omega_in_0=1e30)
    assert s.g.lifecycle is Lifecycle.INVALID and s.g.reason == f"invalid parameters: {msg}"
    assert f"invalid parameters: {msg}" in s.messages(3)
    assert not s.step(1e-5)
    assert f"cannot step: invalid parameters: {msg}" in s.messages(3)


def test_parameter_metadata_matches_the_fmu_table():
    table = {v.name: v for v in GEAR.variables}
    for p in PARAMETERS:
        v = table[p.name]
        assert (v.minimum, v.maximum) == (p.minimum if math.isfinite(p.minimum) else None,
                                          p.maximum if math.isfinite(p.maximum) else None)
        assert PARAMETER_BY_NAME[p.name] is p
