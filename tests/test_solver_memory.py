"""The memory solver (`fracgear.solvers.memory.MemoryStepper`) and its kernel
(`fracgear.solvers.kernels.soe_kernel`), against the tests' own exact references (tests/exact/:
residues + branch cut, rigid mode in closed form with its acceleration in rational arithmetic;
matrix-exponential march for α ∈ {0, 1}; it does not import fracgear).

- the kernel: its symbol matches p^α, its limits, every internal variable relaxes;
- 2 ms on the eight trains of tests/solver_cases.py: ≤ 1e-6 at the default tolerance, ≤ 1e-9 at
  tolerance 1e-9, and from a quasi-static start;
- long runs of the stiff mixed-order train (α = 0.97 and 0.05) and other orders: 1e5 steps (1 s),
  1e6 steps marked slow; error measure per quantity (θ, ω, δ, F) the largest |solver − exact| over
  the sampled times divided by the largest |exact|; bounds ≤ 1e-6 at the default tolerance, ≤ 1e-8
  at tolerance 1e-9; samples every step of the first 2 ms (the start-up vibration) and 200 more points;
- a rigid spin leaves the elastic state alone; fmpy's jittered steps; replay from a saved state.
"""
import exact
import numpy as np
import pytest
import solver_cases
from solver_cases import CASES, STEP, T_END, TORQUE, case_reference

from fracgear import GearTrain, make_stepper, simulate
from fracgear.solvers.base import Stepper
from fracgear.solvers.kernels import soe_kernel


# --- the kernel: a positive sum of exponentials for D^α -----------------------------------------------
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
    """Every internal variable relaxes (rate > 0); the slow part is the scalar spring on δ − δ(0)."""
    k = soe_kernel(alpha, 1e-6, fastest=1e5)
    assert np.all(k.rates > 0) and k.rates.size == k.weights.size
    if alpha in (0.0, 1.0):   # the limits: a spring on δ − δ(0), a dashpot on δ'
        assert k.rates.size == 0 and (k.spring, k.dashpot) == ((1.0, 0.0) if alpha == 0 else (0.0, 1.0))
    else:
        assert k.spring > 0 and k.dashpot > 0 and k.rates.size > 10
    # the time-domain kernel tends to the spring for t → ∞
    np.testing.assert_allclose(k.kernel(1e9), k.spring, rtol=1e-12)


# --- 2 ms against the exact train ------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_default_tolerance_against_the_exact_train(case):
    res = simulate(GearTrain(**CASES[case]), T_END, STEP, *TORQUE)
    err = solver_cases.errors(res, case_reference(case))
    assert max(err.values()) <= 1e-6, err


@pytest.mark.parametrize("case", CASES)
def test_tight_tolerance_against_the_exact_train(case):
    res = simulate(GearTrain(**CASES[case]), T_END, STEP, *TORQUE, tolerance=1e-9)
    err = solver_cases.errors(res, case_reference(case))
    assert max(err.values()) <= 1e-9, err


def test_quasi_static_start_against_the_exact_train():
    """Started from the static deflection of the torques: the exact response from that state."""
    train = GearTrain(alpha_1=0.7, alpha_2=0.2, c_alpha_1=1e6)
    tau = np.array([100.0, 0.0, -258.4])  # Table 1's unbalanced pair: the train accelerates
    res = simulate(train, T_END, STEP, *tau, quasi_static=True)
    theta_qs = res.theta[0]
    ref = solver_cases.exact_response(train, steps=[(0.0, tau)], theta0=theta_qs)
    err = solver_cases.errors(res, ref)
    assert max(err.values()) <= 1e-6, err
    # no start-up transient: δ stays at its initial value
    np.testing.assert_allclose(ref["delta"], np.tile(ref["delta"][0], (201, 1)), rtol=1e-9)


# --- long runs of the stiff mixed-order train --------------------------------------------------------------
H = 1e-5
QUANTITIES = {"theta": slice(0, 3), "omega": slice(3, 6), "delta": slice(6, 8), "force": slice(8, 10)}
BOUND = {1e-6: 1e-6, 1e-9: 1e-8}
# extreme orders mixed: a stiff, nearly viscous first stage, a nearly elastic heavy second one
STIFF_MIXED_ORDERS = dict(alpha_1=0.97, alpha_2=0.05, c_1=2.5e9, c_alpha_1=3e4, c_alpha_2=1e9)
UNBALANCED = np.array([100.0, 30.0, -200.0])   # N·m: the train accelerates


def sample_steps(n, early=200, points=200):
    return np.unique(np.concatenate([np.arange(min(early, n) + 1), np.linspace(0, n, points + 1).round()])).astype(int)


def march(stepper, steps, samples, torque):
    """Outputs at the sampled step indices; steps: step sizes (s); torque(k): τ over step k."""
    out, want, j = np.empty((len(samples), 10)), set(samples.tolist()), 0
    if 0 in want:
        out[0], j = stepper.outputs, 1
    for k, h in enumerate(steps, start=1):
        stepper.step(h, torque(k - 1))
        if k in want:
            out[j] = stepper.outputs
            j += 1
    return out


def exact_outputs(train, times, switches, omega0=(0.0, 0.0, 0.0)):
    J = [train.J_1, train.J_2, train.J_3, train.J_4]
    return exact.train_response(J, train.base_radii, train.stiffnesses, train.c_alphas, train.alphas,
                                times, switches, omega0=omega0)


def output_errors(out, ref):
    return {q: float(np.abs(out[:, sl] - ref[q]).max() / np.abs(ref[q]).max()) for q, sl in QUANTITIES.items()}


def check_long_run(kw, n, switches, omega0, tolerance):
    """Run n steps of H with the piecewise-constant torques `switches` [(t_k, τ_k)] and compare."""
    train = GearTrain(**kw)
    samples = sample_steps(n)
    ref = exact_outputs(train, samples * H, switches, omega0)
    starts = [round(t / H) for t, _ in switches]
    values = [np.asarray(v, float) for _, v in switches]
    torque = lambda k: values[np.searchsorted(starts, k, side="right") - 1]  # noqa: E731
    out = march(make_stepper(train, tolerance=tolerance, omega0=omega0), np.full(n, H), samples, torque)
    err = output_errors(out, ref)
    assert max(err.values()) <= BOUND[tolerance], err
    return err


@pytest.mark.parametrize("tolerance", [1e-6, 1e-9])
def test_accelerating_train_one_second(tolerance):
    """The stiff mixed-order train to 1 s (1e5 steps): unbalanced torque, a reversal at 0.5 s, an initial spin
    of 1000 rad/s."""
    train = GearTrain(**STIFF_MIXED_ORDERS)
    omega0 = 1000.0 * train.rigid_mode + np.array([0.0, 0.3, 0.0])
    check_long_run(STIFF_MIXED_ORDERS, 100_000, [(0.0, UNBALANCED), (0.5, [-50.0, 10.0, 120.0])], omega0, tolerance)


@pytest.mark.parametrize("tolerance", [1e-6, 1e-9])
def test_balanced_torque_one_second(tolerance):
    """Balanced torque: θ and ω are the small elastic motion; no spurious rigid drift from round-off."""
    train = GearTrain(**STIFF_MIXED_ORDERS)
    tau = np.array([100.0, 0.0, -100.0 * train.ratios[2]])
    check_long_run(STIFF_MIXED_ORDERS, 100_000, [(0.0, tau)], (0.0, 0.0, 0.0), tolerance)


@pytest.mark.parametrize("kw", [dict(alpha_1=0.05, alpha_2=0.05), dict(alpha_1=0.3, alpha_2=0.8, c_alpha_2=4e5),
                                dict(alpha_1=0.0, alpha_2=1.0, c_alpha_2=300.0)], ids=["0.05", "0.3_0.8", "0_1"])
def test_other_orders_one_second(kw):
    check_long_run(kw, 100_000, [(0.0, UNBALANCED)], (0.0, 0.0, 0.0), 1e-9)


@pytest.mark.slow
def test_accelerating_train_ten_seconds():
    """1e6 steps, 10 s, at tolerance 1e-9 (the default tolerance is checked over 1 s above)."""
    train = GearTrain(**STIFF_MIXED_ORDERS)
    check_long_run(STIFF_MIXED_ORDERS, 1_000_000, [(0.0, UNBALANCED)], 1000.0 * train.rigid_mode, 1e-9)


def test_rigid_spin_leaves_elastic_state_bit_identical():
    """Ratios 2 and 4 make u0 = (1, 1/2, 1/8) and Gᵀu0 == 0 exact in floating point: a spin of
    1000 rad/s along u0 must leave δ, F and the kernel states bit for bit as without it."""
    train = GearTrain(z_1=40, z_2=80, z_3=20, z_4=80, **STIFF_MIXED_ORDERS)
    u0 = train.rigid_mode
    assert np.array_equal(u0, [1.0, 0.5, 0.125]) and not np.any(train.mesh_vectors.T @ u0)
    still, spun = make_stepper(train), make_stepper(train, omega0=1000.0 * u0)
    for k in range(20_000):
        tau = UNBALANCED if k < 10_000 else np.array([-30.0, 5.0, 80.0])
        still.step(H, tau)
        spun.step(H, tau)
        assert np.array_equal(still.outputs[6:10], spun.outputs[6:10]), k
    a, b = still.get_state(), spun.get_state()
    assert still.modal and np.array_equal(a["z"], b["z"]) and np.array_equal(a["delta0"], b["delta0"])  # modal e
    assert not np.array_equal(still.outputs[3:6], spun.outputs[3:6])


@pytest.mark.parametrize("tolerance", [1e-6, 1e-9])
def test_rigid_spin_changes_delta_by_round_off_only(tolerance):
    """Table-1 geometry: ω0 + 1000·u0 rounded to floats has a non-rigid part of a few ulp of r·1000
    (~2.5e-15 m/s), whose true effect on δ is ~|Δv|/ω_1 ~ 1e-19 m (~5e-14 of max|δ|). Stated bound:
    1e-12 of max|δ| and of max|F| over 1e5 steps."""
    train = GearTrain(**STIFF_MIXED_ORDERS)
    omega0 = np.array([0.0, 0.3, 0.0])
    samples = sample_steps(100_000)
    torque = lambda k: UNBALANCED  # noqa: E731
    a = march(make_stepper(train, tolerance=tolerance, omega0=omega0), np.full(100_000, H), samples, torque)
    b = march(make_stepper(train, tolerance=tolerance, omega0=omega0 + 1000.0 * train.rigid_mode),
              np.full(100_000, H), samples, torque)
    for sl in (QUANTITIES["delta"], QUANTITIES["force"]):
        assert np.abs(a[:, sl] - b[:, sl]).max() <= 1e-12 * np.abs(a[:, sl]).max()


def fmpy_steps(start, interval, n):
    """Communication steps as fmpy's simulateCS computes them: t_k = start + k·interval, h = t_{k+1} − t_k."""
    t = start + np.arange(n + 1) * interval
    return np.diff(t)


def test_fmpy_jittered_steps_match_exact_steps():
    """fmpy's steps jitter by up to ~1e-11 relative (20 distinct values over 1e5 steps), each stepped
    exactly in the modal form; the outputs agree with constant steps to 1e-10 relative and both with
    the exact solution to the tolerance."""
    steps = fmpy_steps(0.0, H, 100_000)
    assert len(np.unique(steps)) > 4 and np.abs(steps / H - 1).max() < 1e-10
    train = GearTrain(**STIFF_MIXED_ORDERS)
    samples = sample_steps(100_000)
    torque = lambda k: UNBALANCED  # noqa: E731
    jitter_st = make_stepper(train, tolerance=1e-9)
    jitter = march(jitter_st, steps, samples, torque)
    const = march(make_stepper(train, tolerance=1e-9), np.full(100_000, H), samples, torque)
    ref = exact_outputs(train, samples * H, [(0.0, UNBALANCED)])
    for q, sl in QUANTITIES.items():
        assert np.abs(jitter[:, sl] - const[:, sl]).max() <= 1e-10 * np.abs(const[:, sl]).max(), q
    assert max(output_errors(jitter, ref).values()) <= 1e-8
    assert jitter_st.modal   # no matrix exponential for any of fmpy's step values


def test_jittered_replay_from_saved_state_is_bit_identical():
    train = GearTrain(**STIFF_MIXED_ORDERS)
    steps = fmpy_steps(0.3, 2e-5, 3000)
    rng = np.random.default_rng(3)
    torques = rng.normal(0.0, 100.0, size=(3000, 3))
    st = make_stepper(train)
    for h, tau in zip(steps[:1000], torques[:1000]):
        st.step(h, tau)
    saved = st.get_state()
    first = [st.step(h, tau) or st.outputs.copy() for h, tau in zip(steps[1000:], torques[1000:])]
    again = make_stepper(train)
    again.set_state(saved)
    second = [again.step(h, tau) or again.outputs.copy() for h, tau in zip(steps[1000:], torques[1000:])]
    assert np.array_equal(np.array(first), np.array(second))


@pytest.mark.parametrize("c_alpha_1", [None, 109105.4580252621], ids=["modal", "matrix-exponential"])
def test_a_step_size_met_before_takes_the_short_path_to_the_same_bits(c_alpha_1):
    """A step with the torques of the last one (a list, as the FMUs pass them) and a step size met before
    goes straight to the step's products (an importer's h = t_{k+1} − t_k takes a few values: fmpy 20
    over 1e5 steps). 3000 steps: fmpy's jittered 10 µs, then 10 µs and 2.5 µs alternating, the torques
    changed every 500 steps; in the modal form and in its matrix-exponential fallback (a mode at
    critical damping). The outputs are bit for bit those of the checked path (the base class's `step`),
    and at every 10th step within the default tolerance's 1e-6 of the exact solution (tests/exact)."""
    kw = {} if c_alpha_1 is None else dict(alpha_1=1.0, alpha_2=1.0, c_alpha_1=c_alpha_1, c_alpha_2=0.0)
    train = GearTrain(**kw)
    steps = fmpy_steps(0.0, H, 1500).tolist() + [H, 0.25 * H] * 750
    times = np.cumsum(steps)
    loads = np.random.default_rng(11).normal(0.0, 100.0, size=(6, 3)).tolist()
    short, checked = make_stepper(train), make_stepper(train)
    assert short.modal is (c_alpha_1 is None)
    out = np.empty((2, 3000, 10))
    for k, h in enumerate(steps):
        tau = list(loads[k // 500])
        short.step(h, tau)
        Stepper.step(checked, h, tau)
        out[0, k], out[1, k] = short.outputs, checked.outputs
    assert len(set(steps)) > 4 and np.array_equal(out[0], out[1]) and short.time == checked.time
    switches = [(0.0 if k == 0 else float(times[500 * k - 1]), loads[k]) for k in range(6)]
    errors = output_errors(out[0, 9::10], exact_outputs(train, times[9::10], switches))
    assert max(errors.values()) <= 1e-6, errors


# --- the modal form and its fallback ---------------------------------------------------------------------
CRITICAL_C_ALPHA_1 = 109105.4580252621   # N.s/m at α_1 = α_2 = 1, c_alpha_2 = 0: a mode at critical damping


@pytest.mark.parametrize("c_alpha_1,modal", [(CRITICAL_C_ALPHA_1, False), (2.0e5, True)],
                         ids=["critical-damping", "over-damped"])
def test_modal_form_and_its_matrix_exponential_fallback_against_the_exact_solution(c_alpha_1, modal):
    """Near critical damping the balanced eigenvectors are nearly parallel (condition ~1e8): the stepper
    says so and steps with the matrix exponential; away from it, the modal form. Both within 1e-12 of
    the exact solution (tests/exact: α = 1 is an ODE, its matrix exponential) over 2000 steps of 10 µs
    (relative to each quantity's peak)."""
    train = GearTrain(alpha_1=1.0, alpha_2=1.0, c_alpha_1=c_alpha_1, c_alpha_2=0.0)
    st = make_stepper(train)
    assert st.modal is modal and (st.modal_condition > st.MODAL_CONDITION_LIMIT) is not modal
    tau = np.array([100.0, 0.0, -258.4])
    out = np.array([st.step(1e-5, tau) or st.outputs.copy() for _ in range(2000)])
    errors = output_errors(out, exact_outputs(train, 1e-5 * np.arange(1, 2001), [(0.0, tau)]))
    assert max(errors.values()) <= 1e-12, errors


def test_a_new_step_size_every_step_equals_the_exact_solution():
    """A variable-step master's steps (a new h each time, 0.6 … 1.4 × 10 µs): the modal form steps each
    exactly: at the step ends the outputs match the exact solution at those times (tests/exact) to the
    default tolerance's 1e-6, as the fixed-step runs do."""
    train = GearTrain()
    rng = np.random.default_rng(7)
    steps = 1e-5 * (0.6 + 0.8 * rng.random(400))
    times = np.cumsum(steps)
    st = make_stepper(train)
    out = []
    for h in steps:
        st.step(h, TORQUE)
        out.append(st.outputs.copy())
    ref = exact_outputs(train, times, [(0.0, TORQUE)])
    errors = output_errors(np.array(out), ref)
    assert max(errors.values()) <= 1e-6, errors
    assert st.modal
