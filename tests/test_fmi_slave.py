"""The shared slave of fracgear.fmi run in-process (the slave classes without the pythonfmu C++
bridge, which tests/test_fmi_contract.py and test_fmu_*.py cover), with hypothesis over
random valid parameter sets and torque histories:

- a run split by an FMU state save, serialisation and restore into a fresh instance equals the
  unsplit run bit for bit;
- invalid parameter values never raise out of the slave: they are rejected with a message naming
  the parameter, the value and the valid range (exitInitializationMode raises on purpose);
- arbitrary (also non-finite or huge) torques: every step either runs with finite outputs or is
  rejected with the state unchanged;
- the inclusive ends of the ranges are valid; a step that breaks the solver keeps the last good
  outputs; a library refusal at start takes the invalid-parameter path.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from GearTransmission import GearTransmission  # the FMI 2.0 slave class (fmu_src/, installed)
from GearTransmission_fmi3 import GearTransmission_fmi3
from hypothesis import given
from hypothesis import strategies as st
from strategies import examples, gear_parameters, histories, torque

from fracgear.fmi.gear import GEAR
from fracgear.fmi.slave import InvalidParameters, Lifecycle
from fracgear.fmi.state_codec import state_from_bytes, state_to_bytes
from fracgear.model.train import PARAMETER_BY_NAME, PARAMETERS
from fracgear.solvers.base import OUTPUT_NAMES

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
        except InvalidParameters:         # an invalid set fails exitInitializationMode (both FMI versions)
            assert g.lifecycle is Lifecycle.INVALID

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
@examples(12)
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
    assert np.array_equal(np.vstack([first, b.run(history[cut:])]), whole, equal_nan=True)
    assert np.all(np.isfinite(whole))


def _invalid_values(p):
    """Invalid values of one gear parameter."""
    bad = [math.nan, math.inf, -math.inf]
    if p.integer:
        return st.integers(-1000, 0)
    lo = (st.floats(-1e30, p.minimum, exclude_max=p.min_inclusive, allow_nan=False) if math.isfinite(p.minimum)
          else st.nothing())
    hi = (st.floats(p.maximum, 1e30, exclude_min=p.max_inclusive, allow_nan=False) if math.isfinite(p.maximum)
          else st.nothing())
    return st.one_of(st.sampled_from(bad), lo, hi)


@pytest.mark.parametrize("kind", sorted(SLAVES))
@examples(40)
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
@examples(40)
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
            assert np.array_equal(out, before, equal_nan=True)
            assert s.g.lifecycle is Lifecycle.STEPPING, s.messages()   # a rejected step, not the error state
        else:
            assert all(math.isfinite(x) for x in tau)
        del s.g.log_queue[:]
    # a sane torque: steps, unless accepted huge torques left a state that now overflows (rejected,
    # state unchanged: the importer must roll back)
    before = s.outputs()
    if not s.step(1e-5, (100.0, 0.0, -258.4)):
        assert s.g.lifecycle is Lifecycle.STEPPING and np.array_equal(s.outputs(), before, equal_nan=True)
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
    assert np.array_equal(s.outputs(), good, equal_nan=True)
    assert s.g.lifecycle is Lifecycle.ERROR and "non-finite outputs" in s.g.reason
    assert not s.step(1e-5)                           # error state
    assert np.array_equal(s.outputs(), good, equal_nan=True)


@pytest.mark.parametrize("kind", sorted(SLAVES))
def test_deferred_outputs_are_computed_when_read_group_by_group(kind, monkeypatch):
    """The mesh outputs and the energy outputs are computed from the model only when an importer reads
    one of their group, once per communication point, and then equal the stepper's own values."""
    s = Slave(kind)
    st_ = s.g.model_state
    calls = {"mesh_outputs": 0, "energy": 0}
    own = {name: getattr(st_, name) for name in calls}
    for name in calls:
        def counted(*args, _name=name):
            calls[_name] += 1
            return own[_name](*args)
        monkeypatch.setattr(st_, name, counted)
    for _ in range(5):
        assert s.step(1e-5, (100.0, 0.0, -258.4))
        s.outputs()
    assert calls == {"mesh_outputs": 0, "energy": 0}
    mesh = s.g.values(("contact_1", "dynamic_factor_2"))
    s.g.values(("mesh_frequency_1",))
    assert calls == {"mesh_outputs": 1, "energy": 0}
    heat = s.g.values(("heat_flow", "energy_stored", "contact_2"))
    assert calls == {"mesh_outputs": 1, "energy": 1}
    want_mesh, want_energy = own["mesh_outputs"](), own["energy"]()
    assert mesh == [want_mesh[0], want_mesh[5]] and heat == [want_energy[0], want_energy[2], want_mesh[1]]
    assert s.step(1e-5)
    s.g.values(("dynamic_factor_1", "energy_dissipated"))
    assert calls == {"mesh_outputs": 2, "energy": 2}


@pytest.mark.parametrize("kind", sorted(SLAVES))
def test_a_library_refusal_at_start_takes_the_invalid_parameter_path(kind, monkeypatch):
    """A ValueError the library raises when the stepper is built (e.g. an initial state the linear
    model cannot mean) is reported like an invalid parameter, its message passed through whole."""
    import fracgear.fmi.gear as models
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
