"""The memory solver with a nonlinear mesh (`fracgear.solvers.contact.ContactStepper`) against independent
solutions: the α = 0 backlash train in piecewise closed form, DOP853 with events for α ∈ {0, 1}
(backlash with the force limit, stiffness wave, transmission error), the exact fractional train
(residues + branch cut) for the first impact at fractional α, conservation of energy over 1e4
(and, marked slow, 1e5) steps of elastic rattle, and the invariances of the physics. Tolerances
are relative to the largest |value| of each quantity over the run.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from exact import train_response
from mesh_reference import Train, elastic_backlash, ode_mesh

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
                      (gt.ste_amplitude_2, gt.ste_second_2, gt.ste_third_2)))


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
    """α = 0: 18 impacts in 3 ms; with event_tolerance 1e-12 the solver follows the closed form to
    ~1e-10; the error of the first impact falls like event_tolerance² (no force jump at α = 0)."""
    gt = GearTrain(alpha_1=0.0, alpha_2=0.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, backlash_1=20e-6)
    tau, h, n = np.array([20.0, 0.0, 0.0]), 1e-5, 300
    times = []
    ref = elastic_backlash(reference_train(gt), tau, np.arange(1, n + 1) * h, (0, 0, 0), (0, 0, 0), times)
    assert len(times) == 18
    out, contact, st = run(gt, tau, n, h, event_tolerance=1e-12)
    assert st.events == 18
    assert max(errors(out, ref)) <= 1e-8
    assert set(contact[:, 0]) == {0, 1}
    first = []
    for tol in (1e-8, 1e-9):
        out, _, _ = run(gt, tau, 40, h, event_tolerance=tol)
        first.append(errors(out, ref[:40])[3])
    order = math.log10(first[0] / first[1])
    assert 1.5 <= order <= 2.5, (first, order)


def test_viscous_backlash_with_the_force_limit_against_dop853():
    """α = 1: the dashpot makes the force jump at contact and the force limit engage before the
    flanks part; the contact states agree step by step, the error falls like event_tolerance."""
    gt = GearTrain(alpha_1=1.0, alpha_2=1.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, backlash_1=20e-6)
    tau, h, n = np.array([20.0, 0.0, 0.0]), 1e-5, 300
    ref = ode_mesh(reference_train(gt), (1.0, 1.0), tau, np.arange(1, n + 1) * h, np.zeros(3), np.zeros(3))
    # the run has force-limited stretches: flanks overlapping (δ > b/2) while no force is transmitted
    assert np.any((ref[:, 6] > 10e-6) & (ref[:, 8] == 0.0))
    errs = []
    for tol in (1e-9, 1e-11):
        out, contact, st = run(gt, tau, n, h, event_tolerance=tol)
        assert np.array_equal(contact[:, 0], ref[:, 10])
        assert np.all(out[contact[:, 0] == 0, 8] == 0.0)
        errs.append(max(errors(out, ref)))
    assert errs[1] <= 5e-6
    assert errs[0] / errs[1] >= 20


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


@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_stiffness_wave_against_dop853(alpha):
    """Rectangular stiffness waves on both meshes at 300 rad/s: the level changes are events in
    roll angle; the error falls like event_tolerance (the force jumps at a level change)."""
    gt = GearTrain(alpha_1=alpha, alpha_2=alpha, c_alpha_1=1.5e4, c_alpha_2=1.5e4, stiffness_ratio_1=1.5,
                   stiffness_ratio_2=1.3)
    h, n = 1e-5, 300
    omega0 = tuple(300 * U0)
    ref = ode_mesh(reference_train(gt), (alpha, alpha), BALANCED, np.arange(1, n + 1) * h, np.zeros(3),
                   np.array(omega0))
    errs = []
    for tol in (1e-9, 1e-11):
        out, _, st = run(gt, BALANCED, n, h, event_tolerance=tol, omega0=omega0)
        errs.append(max(errors(out, ref)))
    assert st.events == 18
    assert errs[1] <= 1e-6
    assert errs[0] / errs[1] >= 10


def test_transmission_error_is_second_order_in_the_internal_step():
    """STE (harmonics 1 and 2) on mesh 1 with a viscous element (α = 1, the force sees the rate of
    the excitation) at 300 rad/s against DOP853; steps_per_mesh_cycle 64, 128, 256 give 2, 4, 8
    internal steps per 10 µs step."""
    gt = GearTrain(alpha_1=1.0, alpha_2=1.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, ste_amplitude_1=2e-6,
                   ste_second_1=0.5e-6)
    h, n = 1e-5, 300
    omega0 = tuple(300 * U0)
    ref = ode_mesh(reference_train(gt), (1.0, 1.0), BALANCED, np.arange(1, n + 1) * h, np.zeros(3), np.array(omega0))
    errs = []
    for cycle_steps in (64, 128, 256):
        out, _, _ = run(gt, BALANCED, n, h, steps_per_mesh_cycle=cycle_steps, omega0=omega0)
        errs.append(errors(out, ref))
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:])       # per halving of the internal step, per quantity
    assert np.all(orders[:, 2:] >= 1.7), orders   # δ and F
    assert errs[-1, 3] <= 4e-5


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
