"""The `reference` solver (Newmark + product trapezoid) honours step-held torques (issue 15).

A torque switched on mid-run at a grid point is held over the following steps, not averaged with
the torque before it: the error against the exact solution (tests/exact/, residues + branch cut)
falls at second order (observed order asserted in [1.9, 2.1]).
"""
import exact
import numpy as np

from fracgear import GearTrain, simulate

T_END, T_SWITCH = 2e-3, 1e-3
TAU = np.array([100.0, 0.0, -250.0])
SAMPLE = 1e-5
QUANTITIES = ("theta", "omega", "delta", "force")


def test_second_order_on_a_torque_switched_on_mid_run():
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

