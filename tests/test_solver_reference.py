"""The reference solver (`fracgear.solvers.reference.ReferenceStepper`: Newmark + product trapezoid
over the whole history) against the exact train (tests/exact/, residues + branch cut):

- a torque switched on mid-run at a grid point is held over the following steps, not averaged with
  the torque before it: the error falls at second order (observed order asserted in [1.9, 2.1]);
- at a 20x finer step than the other solvers it lands within its discretisation error (5e-3);
- against the memory solver at tolerance 1e-9 its error falls like h²; it needs a constant step.
"""
import exact
import numpy as np
import pytest
import solver_cases

from fracgear import GearTrain, make_stepper, simulate

T_END, T_SWITCH = 2e-3, 1e-3
TAU = np.array([100.0, 0.0, -250.0])
SAMPLE = 1e-5
QUANTITIES = ("theta", "omega", "delta", "force")


def test_second_order_on_a_torque_switched_on_mid_run():
    """Step-held torques: the switch at 1 ms is not smoothed over the step before it."""
    train = GearTrain(alpha_1=0.3, alpha_2=0.7, c_alpha_2=4e5)
    times = np.arange(int(round(T_END / SAMPLE)) + 1) * SAMPLE
    J = [train.J_1, train.J_2, train.J_3, train.J_4]
    ref = exact.train_response(J, train.base_radii, train.stiffnesses, train.c_alphas, train.alphas,
                               times, [(T_SWITCH, TAU)])
    errors = []
    for h in (2.5e-6, 1.25e-6, 6.25e-7):
        n = int(round(T_END / h))
        on = np.arange(n + 1) >= int(round(T_SWITCH / h))     # the switch falls on a grid point
        res = simulate(train, T_END, h, *(np.outer(on, TAU)).T, solver="reference")
        stride = int(round(SAMPLE / h))
        errors.append(max(np.abs(getattr(res, q)[::stride] - ref[q]).max() / np.abs(ref[q]).max()
                          for q in QUANTITIES))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.9) & (orders < 2.1)), (errors, orders)
    assert errors[-1] < 1e-3, errors


@pytest.mark.slow
@pytest.mark.parametrize("case", ["table1", "mixed_0.3_0.8", "elastic"])
def test_fine_step_against_the_exact_train(case):
    """The O(N²) reference at a 20× finer step lands within its discretisation error."""
    c = solver_cases
    res = simulate(GearTrain(**c.CASES[case]), c.T_END, c.STEP / 20, *c.TORQUE, solver="reference")
    err = c.errors(res, c.case_reference(case), stride=20)
    assert max(err.values()) <= 5e-3, err


def test_convergence_order_is_two():
    """Errors of the reference solver against the memory solver at tolerance 1e-9 fall like h²."""
    train = GearTrain(alpha_1=0.3, alpha_2=0.7, c_alpha_2=4e5)
    tau = np.array([100.0, 0.0, -250.0])
    t_end = 5e-4
    exact_delta = simulate(train, t_end, 5e-6, *tau, tolerance=1e-9).delta
    errors = []
    hs = [1e-6, 5e-7, 2.5e-7]
    for h in hs:
        d = simulate(train, t_end, h, *tau, solver="reference").delta[::int(round(5e-6 / h))]
        errors.append(np.abs(d - exact_delta).max() / np.abs(exact_delta).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8) and np.all(orders < 2.2), (errors, orders)


def test_needs_a_constant_step():
    st = make_stepper(GearTrain(), "reference")
    st.step(1e-6, [1.0, 0, 0])
    with pytest.raises(ValueError, match="constant step"):
        st.step(2e-6, [1.0, 0, 0])
