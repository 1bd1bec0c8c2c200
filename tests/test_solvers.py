"""What every solver does alike behind `fracgear.make_stepper` (the Stepper contract): physics checks
(static forces, energy, quasi-static start, rigid rotation), state save/restore, the refusal of bad
steps and of initial states beyond the linear model; the solvers against each other and, for a
torque history from a pre-strained moving start, against the exact train (tests/exact/).
Each solver's own checks are in tests/test_solver_<name>.py."""
import math

import numpy as np
import pytest
import solver_cases
from solver_cases import STEP, T_END, TORQUE

from fracgear import GearTrain, make_stepper, simulate


def balanced(train, tau_in=100.0):
    return np.array([tau_in, 0.0, -tau_in * train.ratios[2]])


@pytest.mark.parametrize("solver", ["memory", "reference", "modal"])
def test_balanced_step_torque_settles_at_static_mesh_force(solver):
    """Balanced step torques: the mesh forces settle at F_1 = τ_in/r_1 and F_2 = F_1 r_2/r_3."""
    train = GearTrain(alpha_1=0.8, alpha_2=0.8, c_alpha_1=3e7, c_alpha_2=3e7)  # well damped
    tau = balanced(train)
    h = 1e-6 if solver == "reference" else 1e-5
    res = simulate(train, 4e-3, h, *tau, solver=solver)
    r = train.base_radii
    F1, F2 = tau[0] / r[0], tau[0] / r[0] * r[1] / r[2]
    # slow fractional creep remains: D^α of the settled deflection still decays like t^{-α}
    np.testing.assert_allclose(res.force[-1], [F1, F2], rtol=2e-3)
    assert np.abs(res.omega[-1]).max() < 0.1 * np.abs(res.omega).max()  # no net torque: the vibration dies out


@pytest.mark.parametrize("solver", ["memory", "modal"])
def test_energy_conservation_elastic(solver):
    """α = 0: the element is a spring c + cα, so kinetic + strain energy equals the work done."""
    train = GearTrain(alpha_1=0.0, alpha_2=0.0)
    tau = np.array([100.0, 20.0, -300.0])
    res = simulate(train, 2e-3, 1e-5, *tau, solver=solver)
    k = train.stiffnesses + train.c_alphas
    kinetic = 0.5 * np.einsum("ni,ij,nj->n", res.omega, train.mass_matrix, res.omega)
    strain = 0.5 * (k * res.delta ** 2).sum(axis=1)
    work = res.theta @ tau
    np.testing.assert_allclose(kinetic + strain, work, rtol=0, atol=1e-9 * np.abs(work).max())
    np.testing.assert_allclose(res.force, k * res.delta, rtol=1e-9, atol=1e-9 * np.abs(res.force).max())


@pytest.mark.parametrize("solver", ["memory", "modal", "reference"])
def test_state_roundtrip_bit_for_bit(solver):
    train = GearTrain()
    st = make_stepper(train, solver)
    rng = np.random.default_rng(1)
    torques = rng.normal(0, 100, size=(40, 3))
    for tau in torques[:20]:
        st.step(1e-5, tau)
    saved = st.get_state()
    first = []
    for tau in torques[20:]:
        st.step(1e-5, tau)
        first.append(st.outputs.copy())
    fresh = make_stepper(train, solver)
    for target in (st, fresh):
        target.set_state(saved)
        again = []
        for tau in torques[20:]:
            target.step(1e-5, tau)
            again.append(target.outputs.copy())
        assert np.array_equal(np.array(first), np.array(again))


def test_state_rejected_by_other_parameters_or_solver():
    st = make_stepper(GearTrain())
    st.step(1e-5, [1.0, 0, 0])
    state = st.get_state()
    with pytest.raises(ValueError, match="different"):
        make_stepper(GearTrain(J_1=0.002)).set_state(state)
    with pytest.raises(ValueError, match="different"):
        make_stepper(GearTrain(), "reference").set_state(state)


@pytest.mark.parametrize("h,tau", [(0.0, [0, 0, 0]), (-1e-5, [0, 0, 0]), (math.nan, [0, 0, 0]),
                                   (1e-5, [math.nan, 0, 0]), (1e-5, [0, math.inf, 0]), (1e-5, [1, 2])])
def test_bad_step_rejected_without_changing_state(h, tau):
    st = make_stepper(GearTrain())
    st.step(1e-5, [100.0, 0, -200.0])
    before = st.get_state()
    with pytest.raises(ValueError):
        st.step(h, tau)
    after = st.get_state()
    assert after["time"] == before["time"]
    for key in ("z", "rigid", "delta0", "outputs"):
        assert np.array_equal(after[key], before[key]), key


def test_unknown_solver_and_bad_tolerance():
    with pytest.raises(ValueError, match="solver = 'fast'.*memory, modal, reference"):
        make_stepper(GearTrain(), "fast")
    with pytest.raises(ValueError, match="tolerance"):
        make_stepper(GearTrain(), tolerance=0.5)


@pytest.mark.parametrize("solver", ["memory", "modal", "reference"])
def test_quasi_static_start_has_no_transient(solver):
    train = GearTrain()
    tau = balanced(train)
    res = simulate(train, 1e-3, 1e-5, *tau, solver=solver, quasi_static=True)
    r = train.base_radii
    np.testing.assert_allclose(res.force, np.tile([tau[0] / r[0], tau[0] / r[0] * r[1] / r[2]], (101, 1)), rtol=1e-9)
    assert np.abs(res.omega).max() < 1e-9


def test_initial_speed_rigid_rotation():
    """A rigid initial rotation with no torque keeps spinning with no mesh load."""
    train = GearTrain()
    w0 = 100.0 * train.rigid_mode
    for solver in ("memory", "modal", "reference"):
        res = simulate(train, 1e-3, 1e-5, solver=solver, omega0=w0)
        np.testing.assert_allclose(res.omega, np.tile(w0, (101, 1)), rtol=1e-9)
        np.testing.assert_allclose(res.theta[-1], w0 * 1e-3, rtol=1e-9)
        assert np.abs(res.force).max() < 1e-6 * 100 / train.base_radii[0]


@pytest.mark.parametrize("solver", ["memory", "modal", "reference"])
@pytest.mark.parametrize("kw, name, text", [
    (dict(omega0=(1e30, 0.0, 0.0)), "omega0", "r_1·omega_in − r_2·omega_mid"),
    (dict(theta0=(0.0, 0.0, 1.0)), "theta0", "r_3·theta_mid − r_4·theta_out"),
    (dict(quasi_static_tau=(1e9, 0.0, 0.0)), "quasi_static_tau", "r_1·theta_in − r_2·theta_mid")])
def test_initial_state_beyond_the_linear_model_is_refused(solver, kw, name, text):
    """A relative rotation of one radian is refused (ω_in(0) = 1e30 would give deflections of ~1e18 m)."""
    with pytest.raises(ValueError) as info:
        make_stepper(GearTrain(), solver, **kw)
    msg = str(info.value)
    assert msg.startswith(f"{name} = ") and text in msg and "valid range" in msg, msg


def test_initial_state_limits_are_one_radian_of_relative_rotation():
    train = GearTrain()
    r = train.base_radii
    w1 = math.sqrt(train.modal_omega2[1])
    make_stepper(train, theta0=(0.99, 0.0, 0.0), omega0=(0.99 * w1, 0.0, 0.0))   # δ_1 = 0.99 r_1
    with pytest.raises(ValueError, match="theta0"):
        make_stepper(train, theta0=(1.01, 0.0, 0.0))
    with pytest.raises(ValueError, match="omega0"):
        make_stepper(train, omega0=(1.01 * w1, 0.0, 0.0))
    big = 1e12 * train.rigid_mode        # a fast rigid spin alone is fine: no relative motion
    assert np.abs(make_stepper(train, omega0=big).outputs[6:]).max() < 1e-3 * r[0]


# --- against each other and against the exact train --------------------------------------------------------
def test_torque_history_and_initial_state_against_the_exact_train():
    """Switching torques and an initial spin with pre-strained meshes (Caputo, element relaxed)."""
    train = GearTrain(alpha_1=0.4, alpha_2=0.4)
    theta0 = np.array([0.0, -2e-5, 1e-5])
    omega0 = np.array([50.0, 50.0 / train.ratios[0] + 0.3, 50.0 / train.ratios[2]])
    switch = [(0.0, np.array([80.0, 0.0, -100.0])), (5e-4, np.array([-20.0, 5.0, -434.0])),
              (1.2e-3, np.array([0.0, 0.0, 0.0]))]
    ref = solver_cases.exact_response(train, steps=switch, theta0=theta0, omega0=omega0)
    times, tau = solver_cases.TIMES, np.zeros((201, 3))
    for t_k, v in switch:
        tau[times >= t_k - 1e-12] = v
    for solver, bound in (("memory", 1e-6), ("modal", 1e-8)):
        res = simulate(train, T_END, STEP, *tau.T, solver=solver, theta0=theta0, omega0=omega0)
        err = solver_cases.errors(res, ref)
        assert max(err.values()) <= bound, (solver, err)


def test_all_three_solvers_agree():
    train = GearTrain()
    m = simulate(train, 1e-3, 1e-6, *TORQUE, solver="memory", tolerance=1e-9)
    mo = simulate(train, 1e-3, 1e-5, *TORQUE, solver="modal")
    r = simulate(train, 1e-3, 1e-6, *TORQUE, solver="reference")
    for q in solver_cases.QUANTITIES:
        a, b, c = getattr(m, q)[::10], getattr(mo, q), getattr(r, q)[::10]
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-8 * scale
        assert np.abs(c - b).max() <= 1e-2 * scale
