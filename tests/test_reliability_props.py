"""Property-based tests (hypothesis) of the library steppers over random valid parameter sets and
torque histories: the outputs stay finite; the memory and the modal solver agree where both apply
(proportional coupling); a run split by a state save/restore equals the unsplit run bit for bit;
a state of other parameters, solver or tolerance is refused. The same properties of the FMU slave
classes run in-process: tests/test_fmi_slave.py.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import examples, gear_parameters, histories

from fracgear.model.train import GearTrain
from fracgear.solvers import make_stepper
from fracgear.solvers.base import OUTPUT_NAMES


def run_stepper(stepper, history):
    rows = []
    for h, tau in history:
        stepper.step(h, tau)
        rows.append(stepper.outputs.copy())
    return np.array(rows)


# --- library -------------------------------------------------------------------------------------
@examples(30)
@given(params=gear_parameters(), history=histories())
def test_memory_solver_outputs_are_finite(params, history):
    st_ = make_stepper(GearTrain(**params), "memory")
    out = run_stepper(st_, history)
    assert np.all(np.isfinite(out))


@examples(20)
@given(params=gear_parameters(proportional=True), history=histories(max_size=12))
def test_memory_and_modal_solvers_agree(params, history):
    train = GearTrain(**params)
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
@examples(12)
@given(data=st.data())
def test_split_run_equals_unsplit_run_library(solver, data):
    params = data.draw(gear_parameters(proportional=solver == "modal"))
    history = data.draw(histories(min_size=4, max_size=14, constant_step=solver == "reference"))
    cut = data.draw(st.integers(1, len(history) - 1))
    train = GearTrain(**params)
    assume(solver != "modal" or train.is_proportional)
    whole = run_stepper(make_stepper(train, solver), history)
    a = make_stepper(train, solver)
    first = run_stepper(a, history[:cut])
    state = a.get_state()
    a.step(1e-5 if solver != "reference" else history[0][0], (1e4, 0.0, 0.0))   # disturb, then roll back
    b = make_stepper(GearTrain(**params), solver)                     # a fresh one too
    b.set_state(state)
    a.set_state(state)
    assert np.array_equal(np.vstack([first, run_stepper(a, history[cut:])]), whole)
    assert np.array_equal(np.vstack([first, run_stepper(b, history[cut:])]), whole)


def test_library_rejects_states_of_other_parameters_solver_or_tolerance():
    train = GearTrain()
    a = make_stepper(train, "memory", tolerance=1e-6)
    a.step(1e-5, (100.0, 0.0, -258.4))
    state = a.get_state()
    for other in (make_stepper(GearTrain(J_1=0.002), "memory"),
                  make_stepper(train, "memory", tolerance=1.2e-6),   # same number of kernel nodes
                  make_stepper(train, "reference")):
        before = other.outputs.copy()
        with pytest.raises(ValueError, match="different solver or different parameters"):
            other.set_state(state)
        assert np.array_equal(other.outputs, before)


