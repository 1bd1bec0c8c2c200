"""The trains, torque and time grid on which tests/test_solver_*.py and test_solvers.py check the
solvers against the exact train (tests/exact/: residues + branch cut, independent of fracgear).

Error measure: max over the time grid of |solver − exact|, divided by the largest |exact| of each
quantity (θ, ω, δ, F).
"""
from __future__ import annotations

import functools

import exact
import numpy as np

from fracgear import GearTrain

T_END, STEP = 2e-3, 1e-5
TIMES = np.arange(201) * STEP
QUANTITIES = ("theta", "omega", "delta", "force")
TORQUE = np.array([100.0, 10.0, -300.0])

CASES = {
    "table1": {},
    "mixed_0.3_0.8": dict(alpha_1=0.3, alpha_2=0.8, c_alpha_2=4e5),
    "elastic": dict(alpha_1=0.0, alpha_2=0.0),
    "viscous": dict(alpha_1=1.0, alpha_2=1.0, c_alpha_1=300.0, c_alpha_2=300.0),
    "elastic_viscous": dict(alpha_1=0.0, alpha_2=1.0, c_alpha_2=300.0),
    "alpha_0.1": dict(alpha_1=0.1, alpha_2=0.1),
    "alpha_0.9_heavy": dict(alpha_1=0.9, alpha_2=0.9, c_alpha_1=2e4, c_alpha_2=2e4),
    "nonproportional_soft": dict(c_1=3.45e8, c_2=5e8, c_alpha_1=1e6, c_alpha_2=3e6, alpha_1=0.6, alpha_2=0.6),
}
PROPORTIONAL = [c for c in CASES if GearTrain(**CASES[c]).is_proportional]


def exact_response(train, times=TIMES, steps=((0.0, TORQUE),), **kw):
    J = [train.J_1, train.J_2, train.J_3, train.J_4]
    return exact.train_response(J, train.base_radii, train.stiffnesses, train.c_alphas, train.alphas,
                                times, list(steps), **kw)


@functools.cache
def case_reference(case: str) -> dict:
    """The exact response of CASES[case] to TORQUE on TIMES (computed once per process)."""
    return exact_response(GearTrain(**CASES[case]))


def errors(res, ref, stride=1):
    return {q: np.abs(getattr(res, q)[::stride] - ref[q]).max() / np.abs(ref[q]).max() for q in QUANTITIES}
