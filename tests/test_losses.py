"""The losses (mesh efficiencies per direction of power flow, viscous and Coulomb bearing drag, the stuck mode
of a shaft) and the energy outputs (heat_flow, energy_dissipated, energy_stored) of the library.

Against the independent piecewise-exact reference `tests/exact/mesh.py::piecewise_mesh` (α ∈ {0, 1}: a matrix
exponential per phase, events by Brent's method, the dissipation integrated exactly per piece by Van Loan's
block exponential), itself checked against DOP853 and by its own energy account; the energy account of the
library at fractional α; steady running against the efficiencies' power balance; the defaults.
Tolerances: θ, ω, δ, F relative to the largest |value| of each quantity over the run; energies relative to the
energy in play, the work turned over Σ|τ·Δθ| plus the energy stored at the start.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
from exact.mesh import Train, piecewise_mesh

import fracgear
from fracgear import GearTrain
from fracgear.solvers import make_stepper

U0 = GearTrain().rigid_mode
RATIO = GearTrain().ratios[2]
EFFICIENCIES = {"efficiency_1": 0.97, "efficiency_reverse_1": 0.96, "efficiency_2": 0.98, "efficiency_reverse_2": 0.95}
BEARINGS = {"bearing_viscous_in": 1e-4, "bearing_viscous_mid": 2e-4, "bearing_viscous_out": 3e-4,
            "bearing_coulomb_in": 0.5, "bearing_coulomb_mid": 0.3, "bearing_coulomb_out": 1.0}
LOSS_NAMES = (*EFFICIENCIES, *BEARINGS)


def reference_train(gt: GearTrain) -> Train:
    return Train((gt.J_1, gt.J_2, gt.J_3, gt.J_4), gt.base_radii, gt.stiffnesses, gt.c_alphas,
                 backlash=(gt.backlash_1, gt.backlash_2), phase=(gt.mesh_phase_1, gt.mesh_phase_2),
                 contact_ratio=(gt.contact_ratio_1, gt.contact_ratio_2),
                 stiffness_ratio=(gt.stiffness_ratio_1, gt.stiffness_ratio_2),
                 damping_bound=(gt.damping_bound_1, gt.damping_bound_2),
                 efficiency=(gt.efficiency_1, gt.efficiency_2),
                 efficiency_reverse=(gt.efficiency_reverse_1, gt.efficiency_reverse_2),
                 bearing_viscous=(gt.bearing_viscous_in, gt.bearing_viscous_mid, gt.bearing_viscous_out),
                 bearing_coulomb=(gt.bearing_coulomb_in, gt.bearing_coulomb_mid, gt.bearing_coulomb_out))


def run(st, torque, n, h):
    """Steps of h with torque(t) held: outputs (n, 10), contact states (n, 2), energy outputs (n, 3) after each
    step, the work of the held torques Σ τ·Δθ (n,) and the work turned over Σ|τ·Δθ| (n,) from t = 0."""
    out, contact, energy = np.empty((n, 10)), np.empty((n, 2), int), np.empty((n, 3))
    work, turnover = np.empty(n), np.empty(n)
    theta, w, wt = st.outputs[0:3].copy(), 0.0, 0.0
    for k in range(n):
        tau = np.asarray(torque(k * h), float)
        st.step(h, tau)
        out[k], contact[k], energy[k] = st.outputs, st.contact_state(), st.energy()
        dw = tau * (out[k, 0:3] - theta)
        w, wt = w + dw.sum(), wt + np.abs(dw).sum()
        work[k], turnover[k] = w, wt
        theta = out[k, 0:3].copy()
    return out, contact, energy, work, turnover


def errors(a, b):
    """Relative max errors of ω, δ, F."""
    return [float(np.abs(a[:, i:j] - b[:, i:j]).max() / np.abs(b[:, i:j]).max()) for i, j in ((3, 6), (6, 8), (8, 10))]


def reversing(t):
    """50 N·m on the pinion against the lossless balancing load, reversed at 1.5 ms (reverse power flow)."""
    return np.array([50.0, 0.0, -50.0 * RATIO]) * (1.0 if t < 1.5e-3 - 1e-12 else -1.0)


def spin_down(t):
    """No torque (the train coasts to a stop on its bearings and meshes), then 5 N·m on the pinion from 2 ms
    (a break-away)."""
    return np.array([0.0, 0.0, 0.0]) if t < 2e-3 - 1e-12 else np.array([5.0, 0.0, 0.0])


CASES = {   # name: (parameters, torque, switch times, initial speed of the rigid spin (rad/s))
    "efficiencies, reversing": (EFFICIENCIES, reversing, (0.0, 1.5e-3), 20.0),
    "efficiencies + backlash, reversing": ({**EFFICIENCIES, "backlash_1": 20e-6, "backlash_2": 10e-6}, reversing,
                                           (0.0, 1.5e-3), 20.0),
    "spin-down to a stop, break-away": ({**EFFICIENCIES, **BEARINGS}, spin_down, (0.0, 2e-3), 0.3),
    "backlash, spin-down to a stop, break-away": ({**EFFICIENCIES, **BEARINGS, "backlash_1": 20e-6,
                                                   "backlash_2": 20e-6}, spin_down, (0.0, 2e-3), 0.15),
}


def test_the_reference_against_dop853_and_its_own_energy_account():
    """The reference's lossy phases (α = 1, two-sided meshes, efficiencies both ways and bearing drag, the
    train kept moving by the reversing torque at 20 rad/s) against DOP853 on the same equations written
    directly (the receiving gear's factor by the signs of F and ω): within 1e-7 of the peak (measured
    ~1e-9, DOP853's own error); the reference's account Σ τ·Δθ − Δ energy_stored − energy_dissipated (its
    Van Loan integral) within 1e-12 of the work turned over."""
    gt = GearTrain(alpha_1=1.0, alpha_2=1.0, c_alpha_1=1.5e4, c_alpha_2=1.5e4, **EFFICIENCIES, **BEARINGS)
    tr = reference_train(gt)
    t = np.arange(1, 301) * 1e-5
    omega0 = 20.0 * U0
    ref, ext = piecewise_mesh(tr, (1.0, 1.0), [(0.0, reversing(0.0)), (1.5e-3, reversing(1.5e-3))], t,
                              np.zeros(3), omega0, energy=True)
    assert np.all(ext["shaft_mode"] == 1)          # moving throughout: no stop to resolve
    M, G, c, ca = tr.M, tr.G, tr.c, tr.ca

    def rhs(time, y, tau):
        om = y[3:]
        F = c * (G.T @ y[:3]) + ca * (G.T @ om)
        # the receiving gear gets η times the tooth force: the driven gear while F·ω_n > 0, the driver while F·ω_d < 0
        f_in = tr.eta_rev[0] if F[0] * om[0] < 0 else 1.0
        f_2 = tr.eta[0] if F[0] * om[1] > 0 else 1.0
        f_3 = tr.eta_rev[1] if F[1] * om[1] < 0 else 1.0
        f_out = tr.eta[1] if F[1] * om[2] > 0 else 1.0
        torque = tau - np.array([G[0, 0] * f_in * F[0], G[1, 0] * f_2 * F[0] + G[1, 1] * f_3 * F[1],
                                 G[2, 1] * f_out * F[1]]) - tr.bv * om - tr.bc * np.sign(om)
        return np.concatenate((om, torque / M))
    first = t < 1.5e-3 - 1e-12
    a = scipy.integrate.solve_ivp(rhs, (0.0, 1.5e-3), np.concatenate((np.zeros(3), omega0)), method="DOP853",
                                  rtol=1e-12, atol=1e-14, t_eval=t[first], dense_output=True, args=(reversing(0.0),))
    b = scipy.integrate.solve_ivp(rhs, (1.5e-3, t[-1]), a.sol(1.5e-3), method="DOP853", rtol=1e-12, atol=1e-14,
                                  t_eval=t[~first], args=(reversing(1.5e-3),))
    y = np.hstack((a.y, b.y)).T
    dop = np.column_stack((y, y[:, :3] @ G, (y[:, :3] @ G) * c + (y[:, 3:] @ G) * ca))
    assert max(errors(dop, ref)) <= 1e-7, errors(dop, ref)
    stored0 = 0.5 * float(M @ omega0 ** 2)
    account = ext["work"] - (ext["energy_stored"] - stored0) - ext["energy_dissipated"]
    scale = stored0 + np.abs(np.diff(np.vstack((np.zeros(3), ref[:, :3])), axis=0) * 50.0).sum()
    assert np.abs(account).max() <= 1e-12 * scale, np.abs(account).max() / scale


@pytest.mark.parametrize("alpha", [0.0, 1.0])
@pytest.mark.parametrize("case", CASES)
def test_losses_against_the_piecewise_exact_reference(case, alpha):
    """Efficiencies both ways (a reversing torque), bearing drag with a spin-down to a stuck stop and a
    break-away, with and without backlash, α = 0 and 1: speeds, deflections and forces within 1e-6 of their
    peak over 300 steps of 10 µs, the contact states of each step, the energy outputs (energy_stored,
    energy_dissipated) within 1e-8 of the energy in play and heat_flow within 1e-6 of its peak (measured
    at most 9e-11; 5.5e-13 and 1.2e-13; 5e-11). The spin-down without backlash starts with F = 0 on two-sided lossy
    meshes whose force then turns negative (the pinion's bearing brakes it harder than gear 2's); at α = 0,
    where F starts quadratically with a slope that rounding gives either sign, the sign of F has to be found
    at the very start (measured 9.8e-12)."""
    params, torque, switches, speed = CASES[case]
    gt = GearTrain(alpha_1=alpha, alpha_2=alpha, c_alpha_1=1.5e4, c_alpha_2=1.5e4, **params)
    h, n = 1e-5, 300
    omega0 = speed * U0
    ref, ext = piecewise_mesh(reference_train(gt), (alpha, alpha), [(ts, torque(ts)) for ts in switches],
                              np.arange(1, n + 1) * h, np.zeros(3), omega0, energy=True)
    if "stop" in case:      # every shaft stuck before 2 ms (with backlash each on its own), the pinion moving after
        assert np.all(ext["shaft_mode"] == 0, axis=1).any() and ext["shaft_mode"][-1, 0] == 1
    out, contact, energy, work, turnover = run(make_stepper(gt, omega0=tuple(omega0)), torque, n, h)
    assert max(errors(out, ref)) <= 1e-6, errors(out, ref)
    for i in (0, 1):
        if params.get(f"backlash_{i + 1}"):
            assert np.array_equal(contact[:, i], ref[:, 10 + i])
    scale = turnover[-1] + 0.5 * float(reference_train(gt).M @ omega0 ** 2)
    err_stored = np.abs(energy[:, 2] - ext["energy_stored"]).max() / scale
    err_dissipated = np.abs(energy[:, 1] - ext["energy_dissipated"]).max() / scale
    err_heat = np.abs(energy[:, 0] - ext["heat_flow"]).max() / np.abs(ext["heat_flow"]).max()
    assert err_stored <= 1e-8 and err_dissipated <= 1e-8 and err_heat <= 1e-6, (err_stored, err_dissipated, err_heat)
    assert np.abs(work - ext["work"]).max() <= 1e-8 * scale


def integrating(st):
    """`st` (a ContactStepper) with energy_dissipated as the heat flow's exact integral per piece (what it
    does with a transmission error) instead of the balance of its work account: the independent way."""
    st._balance = False
    return st


@pytest.mark.parametrize("alpha", [0.5, 0.7])
def test_energy_account_at_fractional_order(alpha):
    """α = 0.5 and 0.7 (the kernel's Maxwell branches store and dissipate), 20 µm of backlash on both meshes,
    efficiencies both ways, bearing drag, the reversing drive torque from 20 rad/s, 300 steps of 10 µs, the
    same motion stepped twice: energy_dissipated by the balance (the default) against the heat flow's exact
    integral over the internal pieces, within 1e-11 of the work turned over at every step (measured 1.5e-13
    and 6.2e-13); the balance's account Σ τ·Δθ − Δ energy_stored − energy_dissipated, Σ τ·Δθ from the
    outputs here, within 1e-12 (measured 1.5e-16); energy_dissipated never decreases."""
    gt = GearTrain(alpha_1=alpha, alpha_2=alpha, backlash_1=20e-6, backlash_2=20e-6, **EFFICIENCIES, **BEARINGS)
    st = make_stepper(gt, omega0=tuple(20.0 * U0))
    stored0 = st.energy()[2]
    out, contact, energy, work, turnover = run(st, reversing, 300, 1e-5)
    assert set(contact[:, 0]) >= {0, 1}             # the teeth separate and strike again
    out_i, _, energy_i, _, _ = run(integrating(make_stepper(gt, omega0=tuple(20.0 * U0))), reversing, 300, 1e-5)
    assert np.array_equal(out, out_i)
    both = np.abs(energy[:, 1] - energy_i[:, 1]).max() / turnover[-1]
    assert both <= 1e-11, both
    account = work - (energy[:, 2] - stored0) - energy[:, 1]
    assert np.abs(account).max() <= 1e-12 * turnover[-1], np.abs(account).max() / turnover[-1]
    increments = np.diff(np.concatenate(([0.0], energy[:, 1])))
    assert increments.min() >= 0.0, f"smallest step increment of energy_dissipated {increments.min():.3e} J"


def test_energy_account_without_events():
    """Viscous bearings alone (a lossy train with no events: the contact solver's long pieces of a 10 µs
    step; integrated, the heat flow's integral doubled up from the level of the Taylor series), α = 0.5, the
    reversing drive torque from 20 rad/s: energy_dissipated by the balance against the exact integral
    within 1e-11 of the work turned over (measured 7.7e-13), never decreasing; the same train without the
    bearings dissipates less."""
    viscous = {"bearing_viscous_in": 1e-2, "bearing_viscous_mid": 2e-2, "bearing_viscous_out": 3e-2}
    st = make_stepper(GearTrain(**viscous), omega0=tuple(20.0 * U0))
    out, contact, energy, work, turnover = run(st, reversing, 300, 1e-5)
    _, _, energy_i, _, _ = run(integrating(make_stepper(GearTrain(**viscous), omega0=tuple(20.0 * U0))),
                               reversing, 300, 1e-5)
    both = np.abs(energy[:, 1] - energy_i[:, 1]).max() / turnover[-1]
    assert both <= 1e-11, both
    assert np.diff(energy[:, 1]).min() >= 0.0
    _, _, lossless, _, _ = run(make_stepper(GearTrain(), omega0=tuple(20.0 * U0)), reversing, 300, 1e-5)
    assert energy[-1, 1] > lossless[-1, 1] > 0.0


def test_steady_running_dissipates_the_efficiencies_share():
    """efficiency_1 = 0.97, efficiency_2 = 0.98, 100 N·m on the pinion at 100 rad/s against the load the
    efficiencies leave (−0.97·0.98·i·100 N·m), quasi-static start: the speeds drift by less than 1e-4 of
    themselves over 25 ms and the mean heat_flow is the power lost, (1 − 0.97·0.98)·1e4 W, to 1e-3 (measured:
    drift 2e-15, heat flow and energy dissipated to 1e-14)."""
    gt = GearTrain(efficiency_1=0.97, efficiency_2=0.98)
    omega0 = 100.0 * U0
    res = fracgear.simulate(gt, t_end=25e-3, step=1e-5, tau_in=100.0, tau_out=-0.97 * 0.98 * RATIO * 100.0,
                            omega0=tuple(omega0), quasi_static=True, energy=True)
    drift = np.abs(res.omega - omega0).max(axis=0) / omega0
    assert drift.max() < 1e-4, drift
    lost = (1.0 - 0.97 * 0.98) * 1e4
    assert abs(res.heat_flow.mean() / lost - 1.0) <= 1e-3, res.heat_flow.mean()
    assert abs(res.energy_dissipated[-1] / (lost * 25e-3) - 1.0) <= 1e-3, res.energy_dissipated[-1]


@pytest.mark.parametrize("backlash", [0.0, 20e-6])
def test_elastic_lossless_train_conserves_energy(backlash):
    """α = 0 on both meshes, no losses, the reversing torque from 20 rad/s: nothing dissipates, and the work of
    the held torques equals the change of energy_stored to rounding (1e-13 of the work turned over; measured
    1.5e-16 and 1.3e-16): a conservation check of the linear solver and, with backlash (the teeth separate and
    strike), of the contact solver. The linear solver's energy_dissipated is exactly 0; the contact solver's,
    its heat-flow integral, within 1e-15 of the work turned over (measured 4.2e-33 J: the force-limit term of
    a flank event, rounding)."""
    gt = GearTrain(alpha_1=0.0, alpha_2=0.0, backlash_1=backlash, backlash_2=backlash)
    st = make_stepper(gt, omega0=tuple(20.0 * U0))
    stored0 = st.energy()[2]
    out, contact, energy, work, turnover = run(st, reversing, 300, 1e-5)
    if backlash:
        assert set(contact[:, 0]) == {-1, 0, 1}
        assert np.abs(energy[:, 0:2]).max() <= 1e-15 * turnover[-1], np.abs(energy[:, 0:2]).max()
    else:
        assert np.all(energy[:, 0:2] == 0.0)
    account = work - (energy[:, 2] - stored0)
    assert np.abs(account).max() <= 1e-13 * turnover[-1], np.abs(account).max() / turnover[-1]


def test_defaults_are_the_lossless_train():
    """The loss parameters given at their defaults are the lossless train, bit for bit (same solver, same
    results, same energy outputs)."""
    explicit = GearTrain(**{name: (1.0 if name.startswith("efficiency") else 0.0) for name in LOSS_NAMES})
    assert explicit.loss_features() == () and explicit == GearTrain()
    kw = dict(t_end=2e-3, step=1e-5, tau_in=100.0, tau_out=-258.4, energy=True)
    a, b = fracgear.simulate(GearTrain(), **kw), fracgear.simulate(explicit, **kw)
    for name in ("theta", "omega", "delta", "force", "heat_flow", "energy_dissipated", "energy_stored"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_lossless_linear_dissipation_is_the_integral_of_heat_flow():
    """Table 1 (α = 0.5) under a load step from rest: heat_flow ≥ 0 (the kernel's Maxwell branches only
    dissipate), and energy_dissipated of the linear solver (the account's closure) equals the integral of
    heat_flow: Simpson's rule on samples every 1e-7 s to 1e-9 of the energy stored (measured 2e-12), and the
    contact solver (a backlash of 1e-16 m that never opens under the load, its dissipation integrated exactly
    per piece) to 1e-8 (measured 6e-11: the clearance's offset b/2 of the deflection, linear in b)."""
    kw = dict(t_end=2e-3, tau_in=100.0, tau_out=-100.0 * RATIO, energy=True)
    fine = fracgear.simulate(GearTrain(), step=1e-7, **kw)
    assert fine.heat_flow.min() >= 0.0, fine.heat_flow.min()
    scale = fine.energy_stored.max()
    simpson = scipy.integrate.simpson(fine.heat_flow, x=fine.time)
    assert abs(fine.energy_dissipated[-1] - simpson) <= 1e-9 * scale, (fine.energy_dissipated[-1], simpson)
    coarse = fracgear.simulate(GearTrain(), step=1e-5, **kw)
    contact = fracgear.simulate(GearTrain(backlash_1=1e-16, backlash_2=1e-16), step=1e-5, **kw)
    assert np.all(contact.force[1:] > 0.0)          # the clearance never opens
    for name in ("heat_flow", "energy_dissipated", "energy_stored"):
        a, b = getattr(coarse, name), getattr(contact, name)
        assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max(), (name, np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("name, value", [("efficiency_1", 0.0), ("efficiency_reverse_2", 1.5),
                                         ("efficiency_2", math.nan), ("bearing_viscous_in", -1.0),
                                         ("bearing_coulomb_out", -1.0)])
def test_invalid_loss_parameters_are_named(name, value):
    with pytest.raises(ValueError, match=rf"{name} = {value!r} is (out of range|not a number); valid range"):
        GearTrain(**{name: value})


@pytest.mark.parametrize("solver", ["modal", "reference"])
def test_the_modal_and_reference_solvers_refuse_losses(solver):
    with pytest.raises(ValueError, match=r"efficiency_1 = 0\.97.*bearing_coulomb_mid = 0\.3.*use solver = 'memory'"):
        make_stepper(GearTrain(efficiency_1=0.97, bearing_coulomb_mid=0.3), solver)
    with pytest.raises(ValueError, match=r"bearing_viscous_out = 0\.001"):
        fracgear.simulate(GearTrain(bearing_viscous_out=1e-3), t_end=1e-4, step=1e-5, solver=solver)


def test_a_refused_step_leaves_a_stuck_shaft_and_the_torques_as_they_were():
    """A step too long for the internal steps (ValueError) with torques that would break a stuck shaft away:
    the state after the refusal equals the state before it (the shaft stuck, the old torques), and the run
    goes on as one that never tried."""
    gt = GearTrain(backlash_1=20e-6, bearing_coulomb_in=1.0)
    st, twin = make_stepper(gt), make_stepper(gt)
    for x in (st, twin):
        x.step(1e-5, [0.5, 0.0, 0.0])
    before = st.get_state()
    assert st.mode[2][0] == 0                      # 0.5 N·m does not move the pinion against 1 N·m
    with pytest.raises(ValueError, match="internal steps"):
        st.step(1.0, [5.0, 0.0, 0.0])
    after = st.get_state()
    assert after.keys() == before.keys()
    for k in before:
        assert np.array_equal(np.asarray(after[k], dtype=object), np.asarray(before[k], dtype=object)), k
    for x in (st, twin):
        x.step(1e-5, [0.5, 0.0, 0.0])
    assert np.array_equal(st.outputs, twin.outputs) and st.energy() == twin.energy() and st.mode == twin.mode
