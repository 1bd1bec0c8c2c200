"""Checks of the exact references in tests/exact/ against each other and against physics.

The references must be right before they can judge the solvers, so every quantity is
computed by at least two independent routes:
  A  fixed-Talbot inversion of the full 3x3 transform in mpmath (two contours each),
  B  rigid mode + residues + branch cut in double precision,
  C  matrix exponential (alpha in {0, 1} only),
plus the scalar oscillator (residues + cut vs mpmath.invertlaplace), the model.md values,
closed forms, modal decoupling, the Caputo definition by quadrature, energy balance
and the static/creep limits.  Tolerances are relative to max |value| of each quantity.
"""
import math

import exact as ex
import mpmath as mp
import numpy as np
import pytest
import scipy.linalg
import scipy.special

T1 = ex.TABLE1
R = np.array(T1["r"])
TAU_BAL = -(R[1] / R[0]) * (R[3] / R[2])          # tau_out / tau_in for uniform rotation
STEPS = [(0.0, (100.0, 0.0, 100.0 * TAU_BAL)), (7e-4, (150.0, 20.0, -300.0))]
TH0 = (1e-4, 2e-5, -3e-5)
OM0 = (0.5, -0.2, 0.1)
T_A = np.union1d(np.linspace(0.0, 2e-3, 21), [7e-4, 1.234e-3])   # 23 points incl. the switch
T_B = np.linspace(0.0, 2e-3, 201)

CASES = {
    "alpha0": dict(alpha=0.0),                                    # extra spring c_alpha
    "alpha1": dict(alpha=1.0, c_alpha=1e4),                       # dashpot, zeta ~ 0.05
    "alpha01": dict(alpha=(0.0, 1.0), c_alpha=(2.5e6, 1e4)),
    "alpha05": dict(alpha=0.5),                                   # Table 1
    "mixed": dict(alpha=(0.3, 0.8), c_alpha=(2e7, 1e5)),
}


def params(name):
    p = dict(T1)
    p.update(CASES[name])
    return p


def rel_err(a, b):
    return {k: float(np.max(np.abs(a[k] - b[k])) / np.max(np.abs(b[k]))) for k in b}


def run(name, method, t, **kw):
    return ex.train_response(**params(name), t=t, torque_steps=STEPS, theta0=TH0, omega0=OM0,
                             method=method, **kw)


# --------------------------------------------------------------------------- train: A vs B vs C
@pytest.mark.slow
@pytest.mark.parametrize("name", ["alpha0", "alpha1", "alpha01"])
def test_integer_alpha_all_three_methods_agree(name):
    a, b, c = run(name, "talbot", T_A), run(name, "cut", T_A), run(name, "expm", T_A)
    for k, e in rel_err(a, b).items():
        assert e < 1e-12, (k, e)
    for k, e in rel_err(c, b).items():
        assert e < 1e-11, (k, e)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["alpha05", "mixed"])
def test_fractional_talbot_and_cut_agree(name):
    a, b = run(name, "talbot", T_A), run(name, "cut", T_A)
    for k, e in rel_err(a, b).items():
        assert e < 1e-12, (k, e)


@pytest.mark.parametrize("name", ["alpha0", "alpha1", "alpha01"])
def test_cut_and_expm_agree_on_full_grid(name):
    b, c = run(name, "cut", T_B), run(name, "expm", T_B)
    for k, e in rel_err(c, b).items():
        assert e < 1e-11, (k, e)


def test_cut_cross_checked_by_talbot_on_a_solver_case():
    """The residue + branch-cut reference the solver tests use (tests/solver_cases.py) agrees with a
    high-precision Talbot inversion (method A) on the mixed-order train."""
    from solver_cases import CASES, QUANTITIES, TIMES, case_reference, exact_response

    from fracgear import GearTrain

    train = GearTrain(**CASES["mixed_0.3_0.8"])
    sub = TIMES[::40]
    talbot = exact_response(train, sub, method="talbot")
    ref = case_reference("mixed_0.3_0.8")
    for q in QUANTITIES:
        assert np.abs(ref[q][::40] - talbot[q]).max() <= 1e-11 * np.abs(ref[q]).max()


def test_initial_state_and_output_layout():
    res = run("alpha05", "cut", np.array([0.0, 1e-4]))
    assert res["theta"].shape == (2, 3) and res["omega"].shape == (2, 3)
    assert res["delta"].shape == (2, 2) and res["force"].shape == (2, 2)
    d0 = np.array([R[0] * TH0[0] - R[1] * TH0[1], R[2] * TH0[1] - R[3] * TH0[2]])
    np.testing.assert_allclose(res["theta"][0], TH0, rtol=1e-15)
    np.testing.assert_allclose(res["omega"][0], OM0, rtol=1e-15)
    np.testing.assert_allclose(res["delta"][0], d0, rtol=1e-13)
    np.testing.assert_allclose(res["force"][0], T1["c"] * d0, rtol=1e-13)   # relaxed element


def test_unsorted_times_and_switch_times():
    t = np.array([1.5e-3, 0.0, 7e-4, 3e-4, 7e-4])
    ref = run("alpha05", "cut", np.sort(t))
    res = run("alpha05", "cut", t)
    order = np.argsort(t, kind="stable")
    for k in ref:
        np.testing.assert_array_equal(res[k][order], ref[k])


# --------------------------------------------------------------------------- the guard on method A
def test_mpmath_default_talbot_drops_the_mode():
    """The pitfall model.md warns about, reproduced: default degree at omega*t ~ 130."""
    w, t = 1.0, 132.0
    with mp.workdps(15):
        default = float(mp.invertlaplace(lambda p: 1 / (p * p + w * w), t, method="talbot"))
    assert abs(default - math.sin(w * t)) > 1e-3
    # single_mode's Talbot ties the degree to the pole modulus and agrees with the cut
    a, b = 0.0072 * 4.0, 4.0                     # lightly damped, omega = 2, omega*t = 66
    tt = np.array([33.0])
    m = ex.single_mode(tt, 0.5, a, b, 0.0, 1.0, method="talbot")
    c = ex.single_mode(tt, 0.5, a, b, 0.0, 1.0, method="cut")
    assert abs(m["xi"][0] - c["xi"][0]) < 1e-13


@pytest.mark.slow
def test_talbot_cross_check_raises_when_a_contour_is_too_small(monkeypatch):
    # first contour with too low a degree for the 10.5 kHz mode at t = 2 ms
    monkeypatch.setattr(ex.talbot, "TALBOT_SETTINGS", ((0.6, 8, 16.0, 0), (2.6, 44, 10.0, 10)))
    with pytest.raises(RuntimeError, match="disagrees"):
        ex.train_response(**params("alpha05"), t=np.array([1e-3, 2e-3]), torque_steps=STEPS,
                          method="talbot")


# --------------------------------------------------------------------------- physics of the train
def test_balanced_torques_settle_and_teeth_creep():
    """tau_out = -tau_in (r2/r1)(r4/r3): F1 -> tau_in/r1, F2 -> F1 r2/r3 (like t^-(2+alpha)),
    while the fractional element creeps: delta_i ~ F_i/c (1 - (ca/c) t^-alpha / Gamma(1-alpha))."""
    tin = 100.0
    t = np.array([3e-2, 0.1, 1.0, 10.0, 1e3])
    res = ex.train_response(**T1, t=t, torque_steps=[(0.0, (tin, 0.0, tin * TAU_BAL))])
    F1 = tin / R[0]
    F2 = F1 * R[1] / R[2]
    np.testing.assert_allclose(res["force"][:, 0], F1, rtol=2e-9)
    np.testing.assert_allclose(res["force"][:, 1], F2, rtol=2e-9)
    kap = T1["c_alpha"] / T1["c"]
    creep = -kap * t ** -0.5 / math.gamma(0.5)
    for i, F in enumerate((F1, F2)):
        dev = res["delta"][:, i] / (F / T1["c"]) - 1
        np.testing.assert_allclose(dev, creep, rtol=1e-4)
    # no net acceleration: the rigid mode stays at rest (omega only carries the creep)
    phi0 = np.array([1.0, R[0] / R[1], R[0] * R[2] / (R[1] * R[3])])
    Jd = np.array([T1["J"][0], T1["J"][1] + T1["J"][2], T1["J"][3]])
    assert np.max(np.abs(res["omega"] @ (Jd * phi0))) < 1e-8 * (phi0 @ (Jd * phi0))


def test_unbalanced_torque_accelerates_rigid_mode():
    r1, r2, r3, r4 = R
    phi0 = np.array([1.0, r1 / r2, r1 * r3 / (r2 * r4)])
    Jd = np.array([T1["J"][0], T1["J"][1] + T1["J"][2], T1["J"][3]])
    tau = np.array([100.0, 0.0, -258.4])                  # Table 1 as printed
    acc = phi0 @ tau / (phi0 @ (Jd * phi0))
    t = np.linspace(0, 2e-3, 11)
    for m, name in (("expm", "alpha1"), ("cut", "alpha05")):
        res = ex.train_response(**params(name), t=t, torque_steps=[(0.0, tau)], method=m)
        xi = res["theta"] @ (Jd * phi0) / (phi0 @ (Jd * phi0))
        np.testing.assert_allclose(xi, 0.5 * acc * t * t, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("method", ["expm", "cut"])
def test_energy_conservation_undamped(method):
    """alpha = 0, c_alpha = 0: kinetic + potential energy = work of the held torques."""
    p = dict(T1, alpha=0.0, c_alpha=0.0)
    steps = [(0.0, (100.0, 0.0, -400.0)), (5e-4, (-50.0, 30.0, 200.0)), (1.3e-3, (80.0, 0.0, 0.0))]
    sw = np.array([s[0] for s in steps] + [np.inf])
    t = np.union1d(np.linspace(0, 2e-3, 201), sw[:-1])
    res = ex.train_response(**p, t=t, torque_steps=steps, theta0=TH0, omega0=OM0, method=method)
    Jd = np.array([T1["J"][0], T1["J"][1] + T1["J"][2], T1["J"][3]])
    E = 0.5 * np.sum(Jd * res["omega"] ** 2, axis=1) + 0.5 * T1["c"] * np.sum(res["delta"] ** 2, axis=1)
    th = res["theta"]
    W = np.zeros(t.size)      # work of the held torques, segment by segment
    for n, tn in enumerate(t):
        for j in range(len(steps)):
            if tn > sw[j]:
                end = np.searchsorted(t, min(tn, sw[j + 1]))
                W[n] += (th[end] - th[np.searchsorted(t, sw[j])]) @ np.asarray(steps[j][1])
    assert np.max(np.abs(E - E[0] - W)) < 1e-11 * np.max(np.abs(E))


@pytest.mark.parametrize("name", ["alpha05", "mixed"])
def test_force_is_the_caputo_derivative_of_the_deflection(name):
    """F_i - c_i delta_i = ca_i D^alpha_i delta_i, with the Caputo derivative evaluated by
    quadrature of delta' = G^T omega (an independent check of the initial-value terms and
    of the relaxed element).  The switch at 7e-4 s puts a kink in delta': split there."""
    p = params(name)
    al = np.broadcast_to(p["alpha"], (2,))
    ca = np.broadcast_to(p["c_alpha"], (2,))
    G = np.array([[R[0], 0.0], [-R[1], R[2]], [0.0, -R[3]]])
    n = 300
    tes = (3e-4, 1.3e-3)
    quad = []                      # (te, mesh, nodes, weights)
    for te in tes:
        cuts = [0.0] + [tk for tk, _ in STEPS if 0 < tk < te] + [te]
        for i in range(2):
            for lo, hi in zip(cuts[:-1], cuts[1:]):
                if hi < te:        # smooth weight: Gauss-Legendre
                    x, w = np.polynomial.legendre.leggauss(n)
                    s = lo + (hi - lo) * (1 + x) / 2
                    wt = w * (hi - lo) / 2 * (te - s) ** -al[i]
                else:              # (te - s)^-alpha: Gauss-Jacobi
                    x, w = scipy.special.roots_jacobi(n, -al[i], 0.0)
                    s = lo + (hi - lo) * (1 + x) / 2
                    wt = w * ((hi - lo) / 2) ** (1 - al[i])
                quad.append((te, i, s, wt))
    allt = np.concatenate([np.array(tes)] + [q[2] for q in quad])
    res = run(name, "cut", allt)
    ddot = res["omega"] @ G                      # delta' at every time
    o = len(tes)
    rhs = np.zeros((len(tes), 2))
    for te, i, s, wt in quad:
        rhs[tes.index(te), i] += np.dot(wt, ddot[o:o + s.size, i]) / math.gamma(1 - al[i])
        o += s.size
    lhs = (res["force"][:len(tes)] - T1["c"] * res["delta"][:len(tes)]) / ca
    assert np.max(np.abs(lhs - rhs) / np.abs(rhs)) < 1e-10, (lhs, rhs)


def test_modal_decoupling_matches_single_mode():
    """Proportional coupling (alpha1 = alpha2, ca_i/c_i = kappa): each elastic mode of the
    train is the scalar oscillator of model.md, solved by the separately written code."""
    for alpha in (0.5, 0.0, 1.0):
        p = dict(T1, alpha=alpha) if alpha != 1.0 else dict(T1, alpha=1.0, c_alpha=1e4)
        kap = p["c_alpha"] / p["c"]
        Jd = np.array([T1["J"][0], T1["J"][1] + T1["J"][2], T1["J"][3]])
        G = np.array([[R[0], 0.0], [-R[1], R[2]], [0.0, -R[3]]])
        w2, Phi = scipy.linalg.eigh(p["c"] * G @ G.T, np.diag(Jd))
        res = ex.train_response(**p, t=T_B, torque_steps=STEPS, theta0=TH0, omega0=OM0)
        d_pred = np.zeros((T_B.size, 2))
        v_pred = np.zeros((T_B.size, 2))
        for s in (1, 2):
            ph = Phi[:, s]
            a = kap * w2[s]
            m = ex.single_mode(T_B, alpha, a, w2[s], ph @ (Jd * TH0), ph @ (Jd * OM0),
                               [(tk, ph @ np.asarray(tau)) for tk, tau in STEPS])
            d_pred += np.outer(m["xi"], G.T @ ph)
            v_pred += np.outer(m["xidot"], G.T @ ph)
        assert np.max(np.abs(d_pred - res["delta"])) < 1e-11 * np.max(np.abs(res["delta"]))
        v = res["omega"] @ G
        assert np.max(np.abs(v_pred - v)) < 1e-11 * np.max(np.abs(v))


def test_poles_table1():
    """Principal-sheet poles for Table 1: lightly damped pairs near 5.6 and 10.5 kHz."""
    p = ex.train_poles(**T1)
    up = p[p.imag > 0]
    up = up[np.argsort(up.imag)] / (2 * np.pi)
    assert up.size == 2
    assert 5600 < up[0].imag < 6000 and 10500 < up[1].imag < 11300
    assert np.all(up.real < 0)
    # undamped limit = model.md natural frequencies
    p0 = ex.train_poles(**dict(T1, c_alpha=0.0))
    f0 = np.sort(p0[p0.imag > 0].imag) / (2 * np.pi)
    np.testing.assert_allclose(f0, [5632.8, 10513.1], atol=0.06)


# --------------------------------------------------------------------------- the scalar oscillator
def test_single_mode_model_md_reference_values():
    t = np.array([1.0, 5.0, 10.0])
    res = ex.single_mode(t, 0.5, 1.0, 4.0, xi0=0.0, xidot0=1.0)      # xi = zeta, xidot = eta
    np.testing.assert_allclose(res["xi"][:2], [0.307866176073, -0.131091642911], rtol=0, atol=2e-12)
    np.testing.assert_allclose(res["xidot"][[0, 2]], [-0.557049149512, -0.074601035876], rtol=0, atol=2e-12)


def test_single_mode_against_series():
    """zeta, eta double series of model.md (mpmath, 40 digits) at short times, plus the
    Caputo initial-value term xi0 a L^-1[p^(alpha-1)/P]."""
    al, a, b = 0.3, 0.7, 3.0

    def series(t, shift):   # sum_k (-1)^k sum_j C(k,j) a^j b^(k-j) t^(2k+shift-al j)/Gamma(2k+1+shift-al j)
        with mp.workdps(40):
            t, s = mp.mpf(t), mp.mpf(0)
            for k in range(200):
                term = sum(mp.binomial(k, j) * mp.mpf(a) ** j * mp.mpf(b) ** (k - j)
                           * t ** (2 * k + shift - al * j) / mp.gamma(2 * k + 1 + shift - al * j)
                           for j in range(k + 1))
                s += (-1) ** k * term
                if k > 10 and abs(term) < mp.mpf(10) ** -35:
                    break
            return float(s)

    ts = np.array([0.5, 1.5, 3.0])
    res = ex.single_mode(ts, al, a, b, xi0=1.0, xidot0=0.0)
    for n, tt in enumerate(ts):
        eta = series(tt, 0)                             # L^-1[p/P]
        cap = series(tt, 2 - al)                        # L^-1[p^(al-1)/P]: t^(2k+2-al-al j)
        assert abs(res["xi"][n] - (eta + a * cap)) < 1e-13


def test_single_mode_cut_vs_mpmath_talbot():
    t = np.array([0.0, 0.4, 3.3, 7.5, 20.0])
    args = (0.5, 0.3, 4.0, 0.7, -0.4, [(0.0, 1.0), (3.3, -2.0)])
    c = ex.single_mode(t, *args, method="cut")
    m = ex.single_mode(t, *args, method="talbot")
    for k in c:
        assert np.max(np.abs(c[k] - m[k])) < 1e-12 * np.max(np.abs(c[k])), k


def test_single_mode_alpha_one_closed_form():
    """model.md's corrected alpha = 1 limit (Caputo): e^{-dt}[T0 cos wd t + (T0' + d T0)/wd sin wd t]."""
    a, b, x0, v0 = 0.6, 5.0, 0.8, -1.1
    t = np.linspace(0, 25, 101)
    res = ex.single_mode(t, 1.0, a, b, x0, v0)
    d = a / 2
    wd = math.sqrt(b - d * d)
    ref = np.exp(-d * t) * (x0 * np.cos(wd * t) + (v0 + d * x0) / wd * np.sin(wd * t))
    np.testing.assert_allclose(res["xi"], ref, rtol=0, atol=1e-13)
    # alpha = 0: xi'' + a (xi - xi0) + b xi = 0
    res0 = ex.single_mode(t, 0.0, a, b, x0, v0)
    w = math.sqrt(a + b)
    xs = a * x0 / (a + b)
    ref0 = xs + (x0 - xs) * np.cos(w * t) + v0 / w * np.sin(w * t)
    np.testing.assert_allclose(res0["xi"], ref0, rtol=0, atol=1e-13)


def test_single_mode_continuous_in_alpha_near_one():
    t = np.linspace(0, 10, 6)
    a, b = 0.6, 5.0
    r1 = ex.single_mode(t, 1.0, a, b, 1.0, 0.0)
    r2 = ex.single_mode(t, 0.999, a, b, 1.0, 0.0)
    assert np.max(np.abs(r1["xi"] - r2["xi"])) < 1e-2
    r3 = ex.single_mode(t, 0.999, a, b, 1.0, 0.0, method="talbot", check=False)
    assert np.max(np.abs(r3["xi"] - r2["xi"])) < 1e-12
