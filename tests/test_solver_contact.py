"""The memory solver with a nonlinear mesh (`fracgear.solvers.contact.ContactStepper`) against independent
solutions (tests/exact/mesh.py): for α ∈ {0, 1} the piecewise-exact train (a matrix exponential per
phase, events by Brent's method) with backlash, force limit and stiffness wave at the default settings,
the α = 0 backlash train in modal closed form, DOP853 with events for the transmission error; the exact
fractional train (residues + branch cut) for the first impact at fractional α; results independent of
the communication step with backlash (Table 1, 1e-6 to 5e-4 s steps), also through the native FMU;
conservation of energy over 1e4 (and, marked slow, 1e5) steps of elastic rattle, and the invariances
of the physics. Tolerances are relative to the largest |value| of each quantity over the run.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from exact import train_response
from exact.mesh import Train, elastic_backlash, ode_mesh, piecewise_mesh

from fracgear import GearTrain
from fracgear.solvers import make_stepper
from fracgear.solvers.contact import ContactStepper
from fracgear.solvers.memory import MemoryStepper

U0 = GearTrain().rigid_mode
BALANCED = np.array([20.0, 0.0, -20.0 * U0[0] / U0[2]])   # steady running: no rigid acceleration


def reference_train(gt: GearTrain) -> Train:
    return Train((gt.J_1, gt.J_2, gt.J_3, gt.J_4), gt.base_radii, gt.stiffnesses, gt.c_alphas,
                 backlash=(gt.backlash_1, gt.backlash_2), phase=(gt.mesh_phase_1, gt.mesh_phase_2),
                 contact_ratio=(gt.contact_ratio_1, gt.contact_ratio_2),
                 stiffness_ratio=(gt.stiffness_ratio_1, gt.stiffness_ratio_2),
                 ste=((gt.ste_amplitude_1, gt.ste_second_1, gt.ste_third_1),
                      (gt.ste_amplitude_2, gt.ste_second_2, gt.ste_third_2)),
                 damping_bound=(gt.damping_bound_1, gt.damping_bound_2))


def run(gt, tau, n, h, **kw):
    st = make_stepper(gt, **kw)
    out, contact = np.empty((n, 10)), np.empty((n, 2), int)
    for k in range(n):
        st.step(h, tau)
        out[k] = st.outputs
        contact[k] = st.contact_state()
    return out, contact, st


def errors(a, b):
    """Relative max errors of θ, ω, δ, F."""
    return [np.abs(a[:, i:j] - b[:, i:j]).max() / np.abs(b[:, i:j]).max() for i, j in ((0, 3), (3, 6), (6, 8), (8, 10))]


def test_contact_solver_on_the_linear_mesh_equals_the_memory_solver():
    gt = GearTrain(alpha_1=0.3, alpha_2=0.8)
    tau = np.array([100.0, 0.0, -258.4])
    a = MemoryStepper(gt, omega0=(10, 5, 3))
    b = ContactStepper(gt, omega0=(10, 5, 3))
    worst = 0.0
    for _ in range(2000):
        a.step(1e-5, tau)
        b.step(1e-5, tau)
        worst = max(worst, np.abs(a.outputs - b.outputs).max() / np.abs(a.outputs).max())
    assert worst <= 1e-11
    assert b.events == 0


def test_the_linear_mesh_keeps_the_memory_solver_and_the_other_solvers_refuse_the_new_features():
    assert type(make_stepper(GearTrain())) is MemoryStepper
    assert type(make_stepper(GearTrain(stiffness_ratio_1=1.5, contact_ratio_1=1.0))) is MemoryStepper
    for solver in ("modal", "reference"):
        with pytest.raises(ValueError, match=r"backlash_1 = 2e-05.*use solver = 'memory'"):
            make_stepper(GearTrain(backlash_1=20e-6), solver)
        with pytest.raises(ValueError, match=r"stiffness_ratio_2 = 1.5"):
            make_stepper(GearTrain(stiffness_ratio_2=1.5), solver)


@pytest.mark.parametrize("name, value", [("backlash_1", -1e-6), ("contact_ratio_2", 2.5), ("stiffness_ratio_1", 0.5),
                                         ("mesh_phase_2", 1.0), ("ste_third_1", 1.0)])
def test_invalid_mesh_parameters_are_named(name, value):
    with pytest.raises(ValueError, match=rf"{name} = {value!r} is out of range; valid range"):
        GearTrain(**{name: value})


def test_elastic_backlash_against_the_piecewise_closed_form():
    """α = 0: 18 impacts in 3 ms; at the default settings the solver follows the modal closed form to
    ~1e-10 (measured 2.8e-10: rounding, grown over the run by the nearly grazing impacts near its end,
    as in the closed form itself against a 40-digit solution); a coarse event_tolerance (1e-8 s) only
    brackets the event time more loosely: the state is taken at the root found in the bracket, and the
    first impact is as exact as at the default."""
    gt = GearTrain(alpha_1=0.0, alpha_2=0.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, backlash_1=20e-6)
    tau, h, n = np.array([20.0, 0.0, 0.0]), 1e-5, 300
    times = []
    ref = elastic_backlash(reference_train(gt), tau, np.arange(1, n + 1) * h, (0, 0, 0), (0, 0, 0), times)
    assert len(times) == 18
    out, contact, st = run(gt, tau, n, h)
    # at α = 0 the force limit and the flank reach zero together at a separation: one event or two 1e-15 s
    # apart, by rounding
    assert 18 <= st.events <= 19
    assert max(errors(out, ref)) <= 1e-8
    assert set(contact[:, 0]) == {0, 1}
    out, _, _ = run(gt, tau, 40, h, event_tolerance=1e-8)
    assert max(errors(out, ref[:40])) <= 1e-12


def test_viscous_backlash_with_the_force_limit_and_the_meaning_of_event_tolerance():
    """α = 1: the dashpot makes the force jump at contact and the force limit engage before the
    flanks part; the contact states agree step by step with the piecewise-exact reference (checked
    against DOP853 first), within 1e-9 at the default settings (measured 3.8e-11). event_tolerance is
    the width of the root finder's bracket on each event time: the state is taken at the root found in
    it and the new mode at its end, so that a loose one (1e-8 s, 1e-10 s) gives the same results to
    rounding, a jumping force included."""
    gt = GearTrain(alpha_1=1.0, alpha_2=1.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, backlash_1=20e-6)
    tau, h, n = np.array([20.0, 0.0, 0.0]), 1e-5, 300
    t = np.arange(1, n + 1) * h
    ref = piecewise_mesh(reference_train(gt), (1.0, 1.0), [(0.0, tau)], t, np.zeros(3), np.zeros(3))
    dop = ode_mesh(reference_train(gt), (1.0, 1.0), tau, t, np.zeros(3), np.zeros(3))
    assert max(errors(dop[:, :10], ref[:, :10])) <= 1e-7 and np.array_equal(dop[:, 10], ref[:, 10])
    # the run has force-limited stretches: flanks overlapping (δ > b/2) while no force is transmitted
    assert np.any((ref[:, 6] > 10e-6) & (ref[:, 8] == 0.0))
    runs = []
    for tol in (None, 1e-10, 1e-8):
        out, contact, st = run(gt, tau, n, h, **({} if tol is None else {"event_tolerance": tol}))
        assert np.array_equal(contact[:, 0], ref[:, 10])
        assert np.all(out[contact[:, 0] == 0, 8] == 0.0)
        runs.append(out)
    assert max(errors(runs[0], ref[:, :10])) <= 1e-9
    for out in runs[1:]:       # the chord's roots of looser brackets: rounding, grown over 10 events (measured 1.2e-11)
        assert max(errors(out, runs[0])) <= 1e-10


def reversing(t):
    """Balanced torques (50 N·m on the pinion against the load of the ratio) that reverse at 1.5 ms."""
    return np.array([50.0, 0.0, -50.0 * U0[0] / U0[2]]) * (1.0 if t < 1.5e-3 - 1e-12 else -1.0)


DEFAULT_CASES = {   # name: (mesh parameters, torques, initial speed of the rigid spin)
    "backlash": ({"backlash_1": 20e-6, "backlash_2": 10e-6}, reversing, 0.0),
    "stiffness wave": ({"stiffness_ratio_1": 1.5, "stiffness_ratio_2": 1.3}, lambda t: BALANCED, 300.0),
    "backlash + stiffness wave": ({"backlash_1": 20e-6, "stiffness_ratio_1": 1.5, "stiffness_ratio_2": 1.3},
                                  reversing, 300.0),
}


@pytest.mark.parametrize("alpha", [0.0, 1.0])
@pytest.mark.parametrize("case", DEFAULT_CASES)
def test_default_settings_against_the_piecewise_exact_reference(case, alpha):
    """At the default settings (make_stepper(train) and nothing else) every backlash and stiffness-wave
    case stays within 1e-6 of the peak of θ, ω, δ and F of the piecewise-exact train over 300 steps of
    10 µs with 18–74 events, with the contact states of each step (measured at most 1e-10, and 1.1e-8
    for backlash + stiffness wave at α = 0, where the reference itself moves by 2e-8 with its search
    grid: rounding grown by nearly grazing impacts)."""
    params, torque, speed = DEFAULT_CASES[case]
    gt = GearTrain(alpha_1=alpha, alpha_2=alpha, c_alpha_1=1.5e4, c_alpha_2=1.5e4, **params)
    h, n = 1e-5, 300
    omega0 = speed * U0
    ref = piecewise_mesh(reference_train(gt), (alpha, alpha), [(0.0, torque(0.0)), (1.5e-3, torque(1.5e-3))],
                         np.arange(1, n + 1) * h, np.zeros(3), omega0)
    st = make_stepper(gt, omega0=tuple(omega0))
    out, contact = np.empty((n, 10)), np.empty((n, 2), int)
    for k in range(n):
        st.step(h, torque(k * h))
        out[k], contact[k] = st.outputs, st.contact_state()
    assert st.events >= 18
    assert max(errors(out, ref[:, :10])) <= 1e-6, errors(out, ref[:, :10])
    for i in (0, 1):
        if params.get(f"backlash_{i + 1}"):
            assert np.array_equal(contact[:, i], ref[:, 10 + i])
            assert set(contact[:, i]) >= {0, 1}


def step_independence_run(step, t_end, h):
    """F (2 columns) every 1e-4 s (every step of longer ones) of Table 1 with backlash_1 = 20 µm (and a
    stiffness wave), 50 N·m on the pinion against the balancing load, reversed at 5 ms, stepped by
    `step(h, tau)` at communication steps h."""
    n, every = round(t_end / h), max(1, round(1e-4 / h))
    ratio = GearTrain().ratios[2]
    out = []
    for k in range(n):
        tau_in = 50.0 if (k * h) < 5e-3 - 1e-12 else -50.0
        F = step(h, np.array([tau_in, 0.0, -tau_in * ratio]))
        if (k + 1) % every == 0:
            out.append(np.array(F))
    return np.array(out)


STEP_CASES = {"backlash": {"backlash_1": 20e-6}, "backlash + stiffness wave": {"backlash_1": 20e-6,
                                                                             "stiffness_ratio_1": 1.5}}


@pytest.fixture(scope="module")
def fine_runs():
    """The 1e-6 s runs of STEP_CASES (the library: 1e4 steps each)."""
    out = {}
    for name, params in STEP_CASES.items():
        st = make_stepper(GearTrain(**params))

        def step(h, tau, st=st):
            st.step(h, tau)
            return st.force.copy()
        out[name] = step_independence_run(step, 0.01, 1e-6)
    return out


@pytest.mark.parametrize("h", [1e-4, 5e-4])
@pytest.mark.parametrize("case", STEP_CASES)
def test_backlash_results_do_not_depend_on_the_communication_step(fine_runs, case, h):
    """Table 1 (α = 0.5) with 20 µm of backlash (and a stiffness wave), the torque reversed at 5 ms:
    the teeth separate and strike again within one 1e-4 s step; the forces at 1e-4 s and 5e-4 s steps
    equal those of the 1e-6 s run to 1e-6 of the peak (measured 1e-11 to 1e-10): the pieces are at most
    1/8 of the natural period of the mode and every event is located inside them."""
    st = make_stepper(GearTrain(**STEP_CASES[case]))

    def step(hh, tau):
        st.step(hh, tau)
        return st.force.copy()
    coarse = step_independence_run(step, 0.01, h)
    fine = fine_runs[case][round(h / 1e-4) - 1::round(h / 1e-4)]
    assert np.abs(coarse - fine).max() <= 1e-6 * np.abs(fine).max()
    assert st.events >= 30


@pytest.mark.parametrize("h", [1e-4, 5e-4])
def test_native_fmu_results_do_not_depend_on_the_communication_step(native_fmu2, open_fmu, fine_runs, h):
    """The same through the native FMU (FMI 2.0, fmpy's API): backlash + stiffness wave at 1e-4 s and
    5e-4 s steps against the library's 1e-6 s run, 1e-6 of the peak."""
    case = "backlash + stiffness wave"
    g = open_fmu(native_fmu2).initialize(**STEP_CASES[case])

    def step(hh, tau):
        g.step(hh, tau_in=float(tau[0]), tau_mid=float(tau[1]), tau_out=float(tau[2]))
        return [g.get("F_mesh_1"), g.get("F_mesh_2")]
    coarse = step_independence_run(step, 0.01, h)
    fine = fine_runs[case][round(h / 1e-4) - 1::round(h / 1e-4)]
    assert np.abs(coarse - fine).max() <= 1e-6 * np.abs(fine).max()


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_native_fmu_at_the_default_settings_against_the_piecewise_exact_reference(native_fmu2, open_fmu, alpha):
    """The native FMU (FMI 2.0, fmpy's API) at its default settings, backlash + stiffness wave with the
    reversing torque: within 1e-6 of the peak of the piecewise-exact train, the contact states too."""
    params, torque, speed = DEFAULT_CASES["backlash + stiffness wave"]
    params = {**params, "alpha_1": alpha, "alpha_2": alpha, "c_alpha_1": 1.5e4, "c_alpha_2": 1.5e4}
    gt = GearTrain(**params)
    h, n = 1e-5, 300
    omega0 = speed * U0
    ref = piecewise_mesh(reference_train(gt), (alpha, alpha), [(0.0, torque(0.0)), (1.5e-3, torque(1.5e-3))],
                         np.arange(1, n + 1) * h, np.zeros(3), omega0)
    g = open_fmu(native_fmu2).initialize(**params, omega_in_0=omega0[0], omega_mid_0=omega0[1],
                                         omega_out_0=omega0[2])
    names = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out", "delta_1", "delta_2",
             "F_mesh_1", "F_mesh_2")
    out, contact = np.empty((n, 10)), np.empty(n)
    for k in range(n):
        tau = torque(k * h)
        g.step(h, tau_in=float(tau[0]), tau_mid=float(tau[1]), tau_out=float(tau[2]))
        out[k], contact[k] = [g.get(x) for x in names], g.get("contact_1")
    assert max(errors(out, ref[:, :10])) <= 1e-6, errors(out, ref[:, :10])
    assert np.array_equal(contact, ref[:, 10])


@pytest.mark.parametrize("alpha, c_alpha", [(0.1, 3e8), (0.5, 2.5e6), (0.9, 1e5)])
def test_first_impact_at_fractional_order_against_the_exact_train(alpha, c_alpha):
    """Teeth meeting at 0.05 m/s with the element relaxed: until the force would pull, the contact
    is the linear fractional train with δ_1 measured from the flank, whose exact response (residues
    + branch cut) gives the force and the separation; afterwards the force is 0. The first
    microseconds are left out: there the kernel's resolution (~1/z_hi) limits every memory run
    (docs/performance.md), contact or not."""
    gt = GearTrain(alpha_1=alpha, alpha_2=alpha, c_alpha_1=c_alpha, c_alpha_2=c_alpha, backlash_1=20e-6)
    r, v, h, n = gt.base_radii, 0.05, 1e-6, 200
    exact = train_response((gt.J_1, gt.J_2, gt.J_3, gt.J_4), r, gt.stiffnesses, gt.c_alphas, gt.alphas,
                           np.arange(1, n + 1) * h, [], omega0=(v / r[0], 0, 0), method="cut")
    F = exact["force"][:, 0]
    sep = int(np.argmax(F < 0))          # first step at which the exact linear force would pull
    assert 30 < sep < n
    st = make_stepper(gt, tolerance=1e-9, event_tolerance=1e-13, theta0=(10e-6 / r[0], 0, 0), omega0=(v / r[0], 0, 0))
    out, contact = np.empty((n, 10)), np.empty(n, int)
    for k in range(n):
        st.step(h, np.zeros(3))
        out[k], contact[k] = st.outputs, st.contact_state()[0]
    assert np.all(contact[:sep] == 1) and contact[sep] == 0
    assert np.abs(out[4:sep, 8] - F[4:sep]).max() <= 1e-8 * F.max()
    assert np.abs(out[4:sep, 6] - 10e-6 - exact["delta"][4:sep, 0]).max() <= 1e-8 * np.abs(exact["delta"][:, 0]).max()
    assert np.all(out[contact == 0, 8] == 0.0)


def test_transmission_error_against_dop853():
    """STE (harmonics 1 and 2) on mesh 1 with a viscous element (α = 1, the force sees the rate of the
    excitation) at 300 rad/s against DOP853: at the default settings (one piece per 10 µs step, 41 per
    mesh cycle) within 1e-4 of the peak force (measured 9.2e-6); steps_per_mesh_cycle 64 and 128 (2 and
    4 pieces per step) show the order of the cubic aimed at the piece's own end (measured 4.0 for F and
    δ; beyond, DOP853's own error, ~1e-8, is reached)."""
    gt = GearTrain(alpha_1=1.0, alpha_2=1.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, ste_amplitude_1=2e-6,
                   ste_second_1=0.5e-6)
    h, n = 1e-5, 300
    omega0 = tuple(300 * U0)
    ref = ode_mesh(reference_train(gt), (1.0, 1.0), BALANCED, np.arange(1, n + 1) * h, np.zeros(3), np.array(omega0))
    errs = []
    for settings in ({}, {"steps_per_mesh_cycle": 64}, {"steps_per_mesh_cycle": 128}):
        out, _, _ = run(gt, BALANCED, n, h, omega0=omega0, **settings)
        errs.append(errors(out, ref[:, :10]))
    errs = np.array(errs)
    assert errs[0, 3] <= 1e-4 and errs[0, 2] <= 1e-4, errs[0]
    orders = np.log2(errs[1] / errs[2])          # per halving of the internal step, per quantity
    assert np.all(orders[2:] >= 3.0), orders       # δ and F


def test_a_rigid_spin_does_not_change_the_backlash_response():
    """Backlash alone is indexed by the deflections only: spinning the whole train at 1000 rad/s
    leaves δ, F and the contact states as they are (the roll-indexed excitations are absent)."""
    gt = GearTrain(backlash_1=20e-6, backlash_2=10e-6)
    tau, h, n = np.array([30.0, 0.0, -10.0]), 1e-5, 400
    a, ca, _ = run(gt, tau, n, h)
    b, cb, _ = run(gt, tau, n, h, omega0=tuple(1000 * U0))
    assert np.array_equal(ca, cb)
    assert set(ca[:, 0]) >= {0, 1}
    for i, j in ((6, 8), (8, 10)):
        assert np.abs(a[:, i:j] - b[:, i:j]).max() <= 1e-9 * np.abs(a[:, i:j]).max()


@pytest.mark.parametrize("n", [10_000, pytest.param(100_000, marks=pytest.mark.slow)])
def test_elastic_rattle_conserves_energy(n):
    """α = 0, no torque, both meshes with backlash, the train started with relative speeds: the
    rattle (an impact every ~6 steps) is conservative; kinetic + elastic energy stays constant
    over 1e4 steps, and over 1e5 in the slow run."""
    gt = GearTrain(alpha_1=0.0, alpha_2=0.0, c_alpha_1=0.0, c_alpha_2=0.0, backlash_1=20e-6, backlash_2=15e-6)
    st = make_stepper(gt, omega0=(3.0, 0.0, -1.0))
    M, k, b2 = np.diag(gt.mass_matrix), gt.stiffnesses, np.array([gt.backlash_1, gt.backlash_2]) / 2

    def energy():
        g = np.sign(st.delta) * np.maximum(np.abs(st.delta) - b2, 0.0)
        return 0.5 * st.omega @ (M * st.omega) + 0.5 * k @ (g * g)

    e0 = energy()
    worst = 0.0
    for _ in range(n):
        st.step(1e-5, np.zeros(3))
        worst = max(worst, abs(energy() - e0))
    assert st.events > n // 10
    assert worst <= 1e-6 * e0


# --- the damping bound (damping_bound_i) ----------------------------------------------------------------------
BOUND_CASES = {   # name: (α, c_α) on both meshes
    "dashpot, bounded for ~4 µs of each contact": (1.0, 1.5e4),      # c_α g' > c g while t ≲ c_α/c
    "dashpot, bounded over each approach": (1.0, 2e5),
    "elastic with c_alpha > c": (0.0, 5e9),   # f_d = c_α g > c g throughout: F = 2 c g, not (c + c_α) g
}


@pytest.mark.parametrize("case", BOUND_CASES)
def test_damping_bound_against_the_piecewise_exact_reference(case):
    """damping_bound_1 and _2 with backlash on both meshes under the reversing torque: at the default
    settings the solver follows the piecewise-exact train with the bound (its bounded phases F = 2·s·c·g,
    entered and left where f_d − c·g changes sign) within 1e-6 of the peak of θ, ω, δ and F over 300
    steps of 10 µs (measured 2.4e-13 and 4.8e-13 at α = 1, 1.8e-9 at α = 0: rounding grown by grazing
    impacts), with the contact states of each step; |F| ≤ 2·c·|g| at every step, and the bound changes
    the response (the unbounded reference differs by more than 1e-3 of the peak force)."""
    alpha, ca = BOUND_CASES[case]
    params = dict(alpha_1=alpha, alpha_2=alpha, c_alpha_1=ca, c_alpha_2=ca, backlash_1=20e-6, backlash_2=10e-6)
    gt = GearTrain(**params, damping_bound_1=True, damping_bound_2=True)
    h, n = 1e-5, 300
    t, steps = np.arange(1, n + 1) * h, [(0.0, reversing(0.0)), (1.5e-3, reversing(1.5e-3))]
    ref = piecewise_mesh(reference_train(gt), (alpha, alpha), steps, t, np.zeros(3), np.zeros(3))
    unbounded = piecewise_mesh(reference_train(GearTrain(**params)), (alpha, alpha), steps, t, np.zeros(3),
                               np.zeros(3))
    assert errors(unbounded[:, :10], ref[:, :10])[3] > 1e-3
    st = make_stepper(gt)
    out, contact, bounded = np.empty((n, 10)), np.empty((n, 2), int), set()
    for k in range(n):
        st.step(h, reversing(k * h))
        out[k], contact[k] = st.outputs, st.contact_state()
        bounded |= {(i, side) for i, (side, transmits, _) in enumerate(st.mode[:2]) if transmits == 2}
    assert max(errors(out, ref[:, :10])) <= 1e-6, errors(out, ref[:, :10])
    assert np.array_equal(contact, ref[:, 10:12])
    gap = np.array([gt.backlash_1, gt.backlash_2]) / 2
    g = np.sign(out[:, 6:8]) * np.maximum(np.abs(out[:, 6:8]) - gap, 0.0)
    assert np.all(np.abs(out[:, 8:10]) <= 2 * gt.stiffnesses * np.abs(g) * (1 + 1e-12))
    if ca > 1.5e4:                     # long bounded stretches: seen at step ends on both meshes
        assert {i for i, _ in bounded} == {0, 1}, bounded


def test_damping_bound_at_the_first_contact_with_table_1_damping():
    """Table 1's c_α as a dashpot (α = 1), 20 µm of backlash on mesh 1, 100 N·m on the pinion against the
    balancing load from rest, sampled every 1 µs. Without the bound the teeth strike with the dashpot's
    c_α·v (v ≈ 0.25 m/s: 6.3e5 N for well under 1 µs) and the first sample after contact is 16.5× the static
    force. With damping_bound_1 the force starts from 0 (|F| ≤ 2·c·g at every sample; the first sample
    after contact 0.57× the static force), but its peak is 7.8× the static force, not less than 3×: the
    bound takes the dashpot out of the approach (bounded while c_α·g' > c·g, here until close to the
    largest deflection), so the impact is that of an undamped spring 2·c, whose peak from the energy of
    closing the gap under the static force F_s (c·g² = F_s·(b/2 + g), F = 2·c·g) is 7.9× F_s. Any force
    within the bound takes in at most c·g² by the deflection g and is at least c·g at the largest one:
    the same energy gives the floor (1 + √(1 + 4·c·(b/2)/F_s))/2 = 3.95× F_s, which the bounded peak is
    above. At Table 1's α = 0.5 the bound acts for under 1 µs per contact and leaves the peak (6.2×) as
    it is."""
    peaks = {}
    for alpha in (1.0, 0.5):
        for bound in (False, True):
            gt = GearTrain(alpha_1=alpha, alpha_2=alpha, backlash_1=20e-6, damping_bound_1=bound)
            tau = np.array([100.0, 0.0, -100.0 * gt.ratios[2]])
            st = make_stepper(gt)
            static = (st.static_map @ tau)[0]
            F, g = np.empty(2000), np.empty(2000)
            for k in range(2000):
                st.step(1e-6, tau)
                F[k], g[k] = st.force[0], max(st.delta[0] - 10e-6, 0.0)
            first = np.argmax(F > 0)
            peaks[alpha, bound] = F.max() / static, F[first] / static
            if bound:
                assert np.all(2 * gt.c_1 * g * (1 + 1e-12) >= F)
    c, b2 = GearTrain().c_1, 10e-6
    estimate = (static + math.sqrt(static ** 2 + 4 * c * static * b2)) / static    # 2·c·g / F_s
    assert peaks[1.0, False][1] > 10.0 and peaks[1.0, False][0] > 10.0        # measured 16.5
    assert peaks[1.0, True][1] < 1.0                                           # measured 0.57
    assert 0.9 * estimate <= peaks[1.0, True][0] <= 1.02 * estimate, (peaks, estimate)   # 7.8 against 7.9
    floor = (1 + math.sqrt(1 + 4 * c * b2 / static)) / 2                      # any bounded force: 3.95
    assert 3.0 < floor < peaks[1.0, True][0], (floor, peaks)
    assert abs(peaks[0.5, True][0] / peaks[0.5, False][0] - 1.0) <= 1e-2      # 6.18 both


def test_damping_bound_keeps_a_dashpot_dissipative():
    """α = 1, both meshes with backlash and the bound, no torque, the train started with relative speeds:
    the bounded damping force has the sign of g' and at most the dashpot's magnitude, so kinetic + elastic
    energy (½ωᵀMω + Σ½c·g²) never grows from one step to the next (to 1e-12 of its start) over 3000 steps
    of 10 µs with some 70 mesh events, and falls less than without the bound."""
    energies = {}
    for bound in (False, True):
        gt = GearTrain(alpha_1=1.0, alpha_2=1.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, backlash_1=20e-6,
                       backlash_2=15e-6, damping_bound_1=bound, damping_bound_2=bound)
        st = make_stepper(gt, omega0=(3.0, 0.0, -1.0))
        M, k, b2 = np.diag(gt.mass_matrix), gt.stiffnesses, np.array([gt.backlash_1, gt.backlash_2]) / 2

        def energy(st=st, M=M, k=k, b2=b2):
            g = np.sign(st.delta) * np.maximum(np.abs(st.delta) - b2, 0.0)
            return 0.5 * st.omega @ (M * st.omega) + 0.5 * k @ (g * g)

        e = [energy()]
        for _ in range(3000):
            st.step(1e-5, np.zeros(3))
            e.append(energy())
        e = np.array(e)
        assert np.diff(e).max() <= 1e-12 * e[0]
        assert st.events >= 50
        energies[bound] = e
    assert energies[True][-1] > energies[False][-1]


def test_the_damping_bound_needs_backlash():
    """Without backlash (the two-sided mesh, always closed) the bound does not apply, as Modelica's
    ElastoBacklash's for b = 0: the linear memory solver, results bit for bit those without it."""
    tau = np.array([100.0, 0.0, -258.4])
    a, b = make_stepper(GearTrain()), make_stepper(GearTrain(damping_bound_1=True, damping_bound_2=True))
    assert type(b) is MemoryStepper
    c = ContactStepper(GearTrain(stiffness_ratio_1=1.5, damping_bound_1=True))
    d = ContactStepper(GearTrain(stiffness_ratio_1=1.5))
    for _ in range(200):
        for st in (a, b, c, d):
            st.step(1e-5, tau)
        assert np.array_equal(a.outputs, b.outputs) and np.array_equal(c.outputs, d.outputs)


def test_state_in_the_bounded_mode_replays_bit_for_bit():
    """A state saved while mesh 1 is bounded (transmits = 2) restored into a fresh stepper: the same steps."""
    gt = GearTrain(backlash_1=20e-6, backlash_2=10e-6, alpha_1=1.0, damping_bound_1=True, damping_bound_2=True)
    tau = np.array([50.0, 0.0, 0.0])
    st = make_stepper(gt)
    for _ in range(15):
        st.step(1e-5, tau)
    assert st.mode[0][1] == 2
    saved, first = st.get_state(), []
    for _ in range(100):
        st.step(1e-5, -tau)
        first.append(st.outputs.copy())
    other = make_stepper(gt)
    other.set_state(saved)
    for k in range(100):
        other.step(1e-5, -tau)
        assert np.array_equal(other.outputs, first[k])


def test_state_replay_is_bit_identical():
    gt = GearTrain(backlash_1=20e-6, stiffness_ratio_1=1.5, ste_amplitude_2=1e-6)
    tau = np.array([30.0, 0.0, -10.0])
    st = make_stepper(gt, omega0=tuple(200 * U0))
    for _ in range(150):
        st.step(1e-5, tau)
    saved = st.get_state()
    first = []
    for _ in range(150):
        st.step(1e-5, -tau)
        first.append(st.outputs.copy())
    st.set_state(saved)
    for k in range(150):
        st.step(1e-5, -tau)
        assert np.array_equal(st.outputs, first[k])


def test_quasi_static_start_with_backlash_and_stiffness_wave_is_quiet():
    """Started quasi-static, the loaded flank carries the static force from t = 0 on."""
    gt = GearTrain(backlash_1=20e-6, backlash_2=20e-6, stiffness_ratio_1=1.5)
    tau = np.array([100.0, 0.0, -258.4])
    st = make_stepper(gt, quasi_static_tau=tau)
    static = st.static_map @ tau
    assert np.allclose(st.force, static, rtol=1e-12)
    for _ in range(20):
        st.step(1e-6, tau)
    assert np.abs(st.force - static).max() <= 1e-6 * np.abs(static).max()
    assert st.contact_state().tolist() == [1, 1]
