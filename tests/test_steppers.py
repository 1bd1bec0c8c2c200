"""Solver behaviour that needs no exact reference: physics checks, convergence order, state, errors."""
import math

import numpy as np
import pytest

from fracgear import GearTrain, make_stepper, simulate
from fracgear.solvers.kernels import soe_kernel


def balanced(train, tau_in=100.0):
    return np.array([tau_in, 0.0, -tau_in * train.ratios[2]])


@pytest.mark.parametrize("alpha", [0.1, 0.5, 0.9])
@pytest.mark.parametrize("tol", [1e-6, 1e-9])
def test_soe_kernel_symbol_accuracy(alpha, tol):
    """The SOE symbol matches p^α on the imaginary axis over 1e-3…1e5 rad/s to the tolerance."""
    k = soe_kernel(alpha, tol, fastest=7e4)
    assert np.all(k.weights > 0) and k.dashpot > 0
    p = 1j * np.logspace(-3, 5, 300)
    err = np.abs(k.laplace(p) - p ** alpha) / np.abs(p ** alpha)
    assert err.max() < tol


def test_soe_kernel_limits():
    k0, k1 = soe_kernel(0.0, fastest=1.0), soe_kernel(1.0, fastest=1.0)
    p = np.array([1j, 10 + 3j])
    np.testing.assert_allclose(k0.laplace(p), 1.0)   # D^0 δ = δ − δ(0)
    np.testing.assert_allclose(k1.laplace(p), p)     # D^1 δ = δ'


@pytest.mark.parametrize("alpha", [0.0, 0.05, 0.5, 0.97, 1.0])
def test_soe_kernel_slow_part_is_a_spring_not_a_zero_rate_node(alpha):
    """Issue 14: every internal variable relaxes (rate > 0); the slow part is the scalar spring on δ − δ(0)."""
    k = soe_kernel(alpha, 1e-6, fastest=1e5)
    assert np.all(k.rates > 0) and k.rates.size == k.weights.size
    if alpha in (0.0, 1.0):   # the limits: a spring on δ − δ(0), a dashpot on δ'
        assert k.rates.size == 0 and (k.spring, k.dashpot) == ((1.0, 0.0) if alpha == 0 else (0.0, 1.0))
    else:
        assert k.spring > 0 and k.dashpot > 0 and k.rates.size > 10
    # the time-domain kernel tends to the spring for t → ∞
    np.testing.assert_allclose(k.kernel(1e9), k.spring, rtol=1e-12)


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


def test_reference_convergence_order_is_two():
    """Errors of the reference solver against the memory solver at tolerance 1e-9 fall like h²."""
    train = GearTrain(alpha_1=0.3, alpha_2=0.7, c_alpha_2=4e5)
    tau = np.array([100.0, 0.0, -250.0])
    t_end = 5e-4
    exact = simulate(train, t_end, 5e-6, *tau, tolerance=1e-9).delta
    errors = []
    hs = [1e-6, 5e-7, 2.5e-7]
    for h in hs:
        d = simulate(train, t_end, h, *tau, solver="reference").delta[::int(round(5e-6 / h))]
        errors.append(np.abs(d - exact).max() / np.abs(exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8) and np.all(orders < 2.2), (errors, orders)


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
    assert np.array_equal(after["s"], before["s"]) and np.array_equal(after["outputs"], before["outputs"])


def test_modal_needs_proportional_coupling():
    with pytest.raises(ValueError, match="proportional.*memory"):
        make_stepper(GearTrain(alpha_2=0.3), "modal")
    with pytest.raises(ValueError, match="proportional.*memory"):
        make_stepper(GearTrain(c_alpha_2=1e6), "modal")


def test_unknown_solver_and_bad_tolerance():
    with pytest.raises(ValueError, match="solver = 'fast'.*memory, modal, reference"):
        make_stepper(GearTrain(), "fast")
    with pytest.raises(ValueError, match="tolerance"):
        make_stepper(GearTrain(), tolerance=0.5)


def test_reference_needs_constant_step():
    st = make_stepper(GearTrain(), "reference")
    st.step(1e-6, [1.0, 0, 0])
    with pytest.raises(ValueError, match="constant step"):
        st.step(2e-6, [1.0, 0, 0])


def test_simulate_torque_forms_agree():
    train = GearTrain()
    t = np.arange(101) * 1e-5
    f = lambda s: 100.0 if s >= 2e-4 else 0.0  # noqa: E731
    a = simulate(train, 1e-3, 1e-5, tau_in=f, tau_out=-50.0)
    b = simulate(train, 1e-3, 1e-5, tau_in=np.where(t >= 2e-4, 100.0, 0.0), tau_out=np.full(101, -50.0))
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.force, b.force)
    assert a.time[0] == 0.0 and len(a.time) == 101 and a.theta.shape == (101, 3) and a.delta.shape == (101, 2)
    with pytest.raises(ValueError, match="tau_in"):
        simulate(train, 1e-3, 1e-5, tau_in=np.zeros(7))
    with pytest.raises(ValueError, match="multiple"):
        simulate(train, 1e-3, 3e-4)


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
    """Issue 15: ω_in(0) = 1e30 gave deflections of 1.9e18 m; a relative rotation of one radian is refused."""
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
