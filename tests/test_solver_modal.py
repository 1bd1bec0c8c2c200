"""The modal solver (`fracgear.solvers.modal.ModalStepper`, the paper's method): against the exact
train (tests/exact/) on the proportional trains of tests/solver_cases.py, bound 1e-8; it needs
proportional coupling and says so.
"""
import pytest
from solver_cases import CASES, PROPORTIONAL, STEP, T_END, TORQUE, case_reference, errors

from fracgear import GearTrain, make_stepper, simulate


@pytest.mark.parametrize("case", PROPORTIONAL)
def test_modal_against_the_exact_train(case):
    res = simulate(GearTrain(**CASES[case]), T_END, STEP, *TORQUE, solver="modal")
    err = errors(res, case_reference(case))
    assert max(err.values()) <= 1e-8, err


def test_modal_needs_proportional_coupling():
    with pytest.raises(ValueError, match="proportional.*memory"):
        make_stepper(GearTrain(alpha_2=0.3), "modal")
    with pytest.raises(ValueError, match="proportional.*memory"):
        make_stepper(GearTrain(c_alpha_2=1e6), "modal")
