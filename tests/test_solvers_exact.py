"""Each solver against independent exact solutions (tests/exact/, which does not import fracgear).

Error measure: max over the time grid of |solver − exact|, divided by the largest |exact| of each
quantity (θ, ω, δ, F). Bounds: memory ≤ 1e-6 at its default tolerance and ≤ 1e-9 at
tolerance=1e-9; modal ≤ 1e-8; reference ≤ 5e-3 at a 20× finer step (second order, phase error).
"""
import exact
import numpy as np
import pytest

from fracgear import GearTrain, simulate

T_END, STEP = 2e-3, 1e-5
TIMES = np.arange(201) * STEP
QUANTITIES = ("theta", "omega", "delta", "force")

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
TORQUE = np.array([100.0, 10.0, -300.0])


def exact_response(train, times=TIMES, steps=((0.0, TORQUE),), **kw):
    J = [train.J_1, train.J_2, train.J_3, train.J_4]
    return exact.train_response(J, train.base_radii, train.stiffnesses, train.c_alphas, train.alphas,
                                times, list(steps), **kw)


def errors(res, ref, stride=1):
    return {q: np.abs(getattr(res, q)[::stride] - ref[q]).max() / np.abs(ref[q]).max() for q in QUANTITIES}


@pytest.fixture(scope="module")
def references():
    return {name: exact_response(GearTrain(**kw)) for name, kw in CASES.items()}


@pytest.mark.parametrize("case", CASES)
def test_memory_default_tolerance(case, references):
    res = simulate(GearTrain(**CASES[case]), T_END, STEP, *TORQUE)
    err = errors(res, references[case])
    assert max(err.values()) <= 1e-6, err


@pytest.mark.parametrize("case", CASES)
def test_memory_tight_tolerance(case, references):
    res = simulate(GearTrain(**CASES[case]), T_END, STEP, *TORQUE, tolerance=1e-9)
    err = errors(res, references[case])
    assert max(err.values()) <= 1e-9, err


@pytest.mark.parametrize("case", [c for c in CASES if GearTrain(**CASES[c]).is_proportional])
def test_modal(case, references):
    res = simulate(GearTrain(**CASES[case]), T_END, STEP, *TORQUE, solver="modal")
    err = errors(res, references[case])
    assert max(err.values()) <= 1e-8, err


@pytest.mark.slow
@pytest.mark.parametrize("case", ["table1", "mixed_0.3_0.8", "elastic"])
def test_reference_fine_step(case, references):
    """The O(N²) reference at a 20× finer step lands within its discretisation error."""
    res = simulate(GearTrain(**CASES[case]), T_END, STEP / 20, *TORQUE, solver="reference")
    err = errors(res, references[case], stride=20)
    assert max(err.values()) <= 5e-3, err


def test_exact_reference_cross_checked_by_talbot(references):
    """The residue + branch-cut reference agrees with a high-precision Talbot inversion (method A)."""
    train = GearTrain(**CASES["mixed_0.3_0.8"])
    sub = TIMES[::40]
    talbot = exact_response(train, sub, method="talbot")
    for q in QUANTITIES:
        ref = references["mixed_0.3_0.8"][q]
        assert np.abs(ref[::40] - talbot[q]).max() <= 1e-11 * np.abs(ref).max()


def test_torque_history_and_initial_state():
    """Switching torques and an initial spin with pre-strained meshes (Caputo, element relaxed)."""
    train = GearTrain(alpha_1=0.4, alpha_2=0.4)
    theta0 = np.array([0.0, -2e-5, 1e-5])
    omega0 = np.array([50.0, 50.0 / train.ratios[0] + 0.3, 50.0 / train.ratios[2]])
    switch = [(0.0, np.array([80.0, 0.0, -100.0])), (5e-4, np.array([-20.0, 5.0, -434.0])),
              (1.2e-3, np.array([0.0, 0.0, 0.0]))]
    ref = exact_response(train, steps=switch, theta0=theta0, omega0=omega0)
    tau = np.zeros((201, 3))
    for t_k, v in switch:
        tau[TIMES >= t_k - 1e-12] = v
    for solver, bound in (("memory", 1e-6), ("modal", 1e-8)):
        res = simulate(train, T_END, STEP, *tau.T, solver=solver, theta0=theta0, omega0=omega0)
        err = errors(res, ref)
        assert max(err.values()) <= bound, (solver, err)


def test_quasi_static_start_matches_exact():
    """start from the static deflection of the torques: the exact response from that state."""
    train = GearTrain(alpha_1=0.7, alpha_2=0.2, c_alpha_1=1e6)
    tau = np.array([100.0, 0.0, -258.4])  # Table 1's unbalanced pair: the train accelerates
    res = simulate(train, T_END, STEP, *tau, quasi_static=True)
    theta_qs = res.theta[0]
    ref = exact_response(train, steps=[(0.0, tau)], theta0=theta_qs)
    err = errors(res, ref)
    assert max(err.values()) <= 1e-6, err
    # no start-up transient: δ stays at its initial value
    np.testing.assert_allclose(ref["delta"], np.tile(ref["delta"][0], (201, 1)), rtol=1e-9)


def test_all_three_solvers_agree():
    train = GearTrain()
    m = simulate(train, 1e-3, 1e-6, *TORQUE, solver="memory", tolerance=1e-9)
    mo = simulate(train, 1e-3, 1e-5, *TORQUE, solver="modal")
    r = simulate(train, 1e-3, 1e-6, *TORQUE, solver="reference")
    for q in QUANTITIES:
        a, b, c = getattr(m, q)[::10], getattr(mo, q), getattr(r, q)[::10]
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-8 * scale
        assert np.abs(c - b).max() <= 1e-2 * scale
