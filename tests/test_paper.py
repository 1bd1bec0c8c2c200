"""The paper reproduced: modal table, fractional time components for the figures, errata numbers.

Reference numbers are computed here from Table 1 by hand (own matrices, own formulas), not with the
library's GearTrain, so that the tests check the library rather than restate it.
"""
import math

import mpmath
import numpy as np
import pytest

from fracgear.model.train import GearTrain
from fracgear.tooling import paper

# --- Table 1, by hand -----------------------------------------------------------------------
J1, J2, J3, J4 = 0.001837, 0.003837, 0.000071, 0.01740
Z = (51, 72, 19, 73)
MOD = (1.405e-3, 1.405e-3, 2.2175e-3, 2.2175e-3)
C = 3.45e9
R = np.array([m * z * math.cos(math.radians(20)) / 2 for m, z in zip(MOD, Z)])
M_HAND = np.diag([J1, J2 + J3, J4])
G1 = np.array([R[0], -R[1], 0.0])
G2 = np.array([0.0, R[2], -R[3]])
K_HAND = C * (np.outer(G1, G1) + np.outer(G2, G2))
K21, K31, K41 = R[1] / R[0], R[2] / R[0], R[3] / R[0]
LAM, MU = (J2 + J3) / J1, J4 / J1


def corrected_u():
    """Roots of the corrected frequency equation (docs/model.md §4)."""
    tr = 1 + (K21 ** 2 + K31 ** 2) / LAM + K41 ** 2 / MU
    s2 = K31 ** 2 / LAM + K41 ** 2 / MU + K21 ** 2 * K41 ** 2 / (LAM * MU)
    d = math.sqrt(tr * tr - 4 * s2)
    return np.array([0.0, (tr - d) / 2, (tr + d) / 2])


@pytest.fixture(scope="module")
def table():
    return paper.modal_table()


def test_base_radii(table):
    assert np.allclose(np.array(table["base_radii_m"]) * 1e3, [33.667, 47.530, 19.796, 76.058], atol=5e-4)


def test_frequencies_and_u(table):
    f = np.array(table["frequencies_hz"])
    assert f[0] == 0.0
    assert np.allclose(f, [0.0, 5632.8, 10513.1], atol=0.1)
    w02 = C * R[0] ** 2 / J1
    assert table["omega0_squared"] == pytest.approx(w02, rel=1e-12)
    assert np.allclose(table["u"], corrected_u(), atol=1e-10)
    assert np.allclose(table["u"], [0.0, 0.58842, 2.04978], atol=5e-6)
    assert np.allclose(f, np.sqrt(corrected_u() * w02) / (2 * math.pi), rtol=1e-10, atol=1e-9)
    # ω_s² are generalized eigenvalues of (K, M): det(K − ω²M) = 0
    for w2 in table["omega2"][1:]:
        A = K_HAND - w2 * M_HAND
        assert abs(np.linalg.det(A)) < 1e-9 * np.prod(np.linalg.svd(K_HAND + w2 * M_HAND)[1])


def test_mode_shapes_solve_the_eigenproblem(table):
    A = np.array(table["mode_shapes"])
    assert A.shape == (3, 3)
    assert np.allclose(A[:, 0], 1.0)
    for s in range(3):
        resid = (K_HAND - table["omega2"][s] * M_HAND) @ A[s]
        assert np.linalg.norm(resid) < 1e-9 * np.linalg.norm(K_HAND) * np.linalg.norm(A[s])
        u = corrected_u()[s]   # closed form of docs/model.md §4
        closed = [1.0, (1 - u) / K21, K31 * K41 * (1 - u) / (K21 * (K41 ** 2 - MU * u))]
        assert np.allclose(A[s], closed, rtol=1e-9, atol=1e-12)
    assert np.allclose(A[0], [1.0, R[0] / R[1], R[0] * R[2] / (R[1] * R[3])])
    assert np.allclose(A[1], [1, 0.29154, -0.82423], atol=5e-5)
    assert np.allclose(A[2], [1, -0.74360, 0.06902], atol=5e-5)
    # mass-normalised rows: Φᵀ M Φ = I, Φᵀ K Φ = diag(ω²)
    P = np.array(table["mode_shapes_mass_normalised"]).T
    assert np.allclose(P.T @ M_HAND @ P, np.eye(3), atol=1e-10)
    assert np.allclose(P.T @ K_HAND @ P, np.diag(table["omega2"]), rtol=1e-9, atol=1e-3)


def test_strain_energy_shares(table):
    sh = table["strain_energy_share"]
    assert sh[0] == [None, None]
    A = np.array(table["mode_shapes"])
    for s in (1, 2):
        assert sum(sh[s]) == pytest.approx(1.0, abs=1e-12)
        e = np.array([C * (G1 @ A[s]) ** 2, C * (G2 @ A[s]) ** 2])
        assert np.allclose(sh[s], e / e.sum(), rtol=1e-10)
    assert sh[1][1] > 0.9 and sh[2][0] > 0.9   # mode 1 strains stage 2, mode 2 stage 1
    assert np.allclose(table["mesh_deflections"][0], 0.0, atol=1e-15)


def test_omega_alpha_and_proportionality(table):
    assert table["proportional"] is True
    kappa = 2.5e6 / C
    assert np.allclose(table["kappa"], [kappa, kappa])
    assert np.allclose(table["omega_alpha2"], kappa * np.array(table["omega2"]), rtol=1e-9, atol=1e-9)
    assert np.allclose(np.square(table["omega_alpha"]), table["omega_alpha2"], rtol=1e-12)
    t2 = paper.modal_table(GearTrain(alpha_2=0.3))
    assert t2["proportional"] is False
    assert "NOT proportional" in paper.format_modal_table(t2)


def test_json_ready_and_text(table):
    import json

    back = json.loads(json.dumps(table, allow_nan=False))
    assert back["frequencies_hz"] == table["frequencies_hz"]
    text = paper.format_modal_table(table)
    for snippet in ("5632.75", "10513.11", "0.58842", "2.04978", "0.2915", "-0.8242", "proportional"):
        assert snippet in text


def test_other_parameters_scale_as_expected():
    soft = paper.modal_table(GearTrain(c_1=3.45e8, c_2=3.45e8))
    assert np.allclose(soft["frequencies_hz"], np.array([0, 5632.7547, 10513.1108]) / math.sqrt(10), atol=1e-3)
    assert np.allclose(soft["u"], corrected_u(), atol=1e-10)   # u depends on ratios only


# --- the figures' ingredients ------------------------------------------------------------
def test_figure_train_scaling():
    base = GearTrain()
    w1 = math.sqrt(base.modal_omega2[1])
    ref = base.c_alpha_1 / base.c_1 * w1 ** 0.5
    for al in paper.FIGURE_ALPHAS:
        tr = paper.figure_train(base, al, "matched")
        assert tr.alpha_1 == tr.alpha_2 == al and tr.is_proportional
        assert tr.c_alpha_1 / tr.c_1 * w1 ** al == pytest.approx(ref, rel=1e-12)
        a, b = paper.modal_coefficients(tr, 1)
        assert a / w1 ** (2 - al) == pytest.approx(ref, rel=1e-9) and b == pytest.approx(w1 ** 2, rel=1e-12)
    assert paper.figure_train(base, 0.5, "matched").c_alpha_1 == pytest.approx(2.5e6, rel=1e-12)
    assert paper.figure_train(base, 0.8, "fixed").c_alpha_1 == 2.5e6
    with pytest.raises(ValueError, match="proportional"):
        paper.figure_train(GearTrain(c_alpha_2=1e6), 0.5, "fixed")
    with pytest.raises(ValueError, match="scaling"):
        paper.figure_train(base, 0.5, "other")
    with pytest.raises(ValueError, match="proportional"):
        paper.modal_coefficients(GearTrain(alpha_2=0.3), 1)


def test_rigid_mode_components():
    t = np.linspace(0, 1e-3, 11)
    c = paper.time_components(t, 0.5, 0.0, 0.0)
    assert np.all(c["eta"] == 1.0) and np.allclose(c["zeta"], t) and np.all(c["free_x0"] == 1.0)


def test_alpha_one_closed_forms():
    """α = 1: Caputo = damped oscillator with the +δξ0 term; the paper's η has −δξ0."""
    al, a, b = 1.0, 0.27, 1.0
    t = np.linspace(0, 40, 401)
    c = paper.time_components(t, al, a, b)
    d = a / 2
    wd = math.sqrt(b - d * d)
    e = np.exp(-d * t)
    assert np.allclose(c["free_x0"], e * (np.cos(wd * t) + d / wd * np.sin(wd * t)), atol=1e-10)
    assert np.allclose(c["eta"], e * (np.cos(wd * t) - d / wd * np.sin(wd * t)), atol=1e-10)
    assert np.allclose(c["zeta"], e * np.sin(wd * t) / wd, atol=1e-10)


def test_alpha_zero_caputo_keeps_rest_position():
    al, a, b = 0.0, 0.3, 1.0
    t = np.linspace(0, 30, 301)
    c = paper.time_components(t, al, a, b)
    W = math.sqrt(a + b)
    assert np.allclose(c["free_x0"], (a + b * np.cos(W * t)) / (a + b), atol=1e-10)
    assert np.allclose(c["eta"], np.cos(W * t), atol=1e-10)


def _caputo_gl(alpha, a, b, t_end, n):
    """Independent reference: ξ'' + a·D^α ξ + b ξ = 0, ξ(0) = 1, ξ̇(0) = 0, Caputo D^α = RL D^α(ξ − 1),
    Grünwald–Letnikov weights, central differences (first order in h)."""
    h = t_end / n
    w = np.empty(n + 2)
    w[0] = 1.0
    for k in range(1, n + 2):
        w[k] = w[k - 1] * (1 - (alpha + 1) / k)
    z = np.zeros(n + 2)        # z = ξ − 1
    z[1] = -b * h * h / 2
    for k in range(1, n + 1):
        frac = h ** (-alpha) * (w[: k + 1] @ z[k::-1])
        z[k + 1] = 2 * z[k] - z[k - 1] + h * h * (-a * frac - b * z[k] - b)
    return np.arange(n + 2) * h, 1.0 + z


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8])
def test_caputo_free_response_against_grunwald_letnikov(alpha):
    """ξ0·(1 − b·S) is the Caputo free response, also where the stable evaluation is used (√b·t > 5)."""
    a, b = 0.136, 1.0
    tg, xg = _caputo_gl(alpha, a, b, 30.0, 12000)
    t = np.array([2.0, 5.0, 10.0, 20.0, 30.0])
    ref = np.interp(t, tg, xg)
    c = paper.time_components(t, alpha, a, b)
    assert np.allclose(c["free_x0"], ref, atol=4e-3)


def test_free_response_is_consistent_with_zeta():
    """1 − b·S with S = ∫ζ (cubic Hermite quadrature of ζ with ζ' = η) on a figure-like grid."""
    al, a, b = 0.5, 0.136, 1.0
    t = np.linspace(0, 50, 4001)
    c = paper.time_components(t, al, a, b)
    h = np.diff(t)
    inc = h / 2 * (c["zeta"][1:] + c["zeta"][:-1]) + h ** 2 / 12 * (c["eta"][:-1] - c["eta"][1:])
    S = np.concatenate(([0.0], np.cumsum(inc)))
    assert np.allclose(c["free_x0"], 1 - b * S, atol=1e-6)


def test_figure_data_curves():
    data = paper.FigureData(points=50, surface_alphas=3, surface_points=20)
    c = data.curves(1, 0.5)
    assert c.t.size == 50 and c.t[-1] == pytest.approx(8 * 2 * math.pi / data.omega[1])
    assert c.xi[0] == pytest.approx(1.0) and c.eta[0] == pytest.approx(1.0) and c.zeta[0] == 0.0
    assert c.v_ratio == pytest.approx(data.omega[1])       # ξ̇0 = ω_1 ξ0
    assert np.allclose(c.xi_rl, c.eta + c.v_ratio * c.zeta)  # the paper's reading ξ0 η + ξ̇0 ζ
    assert abs(c.xi - c.xi_rl).max() > 1e-2                 # Caputo differs from it for α = 0.5
    r = data.curves(0, 0.3)
    assert np.allclose(r.xi, 1 + data.omega[1] * r.t)
    al, t, Zs = data.surface(2, "eta")
    assert Zs.shape == (3, 20) and np.allclose(Zs[:, 0], 1.0)
    assert len(data.jobs(list(paper.FIGURES))) == len({(s, a, t is None) for s, a, t in data.jobs(list(paper.FIGURES))})


# --- numbers quoted in the errata of docs/model.md -------------------------------------------
def test_errata_printed_frequency_equation():
    """(2.10) as printed: roots 0, 3.804, 22.849; its listed cofactors are not a null vector."""
    def printed(u):
        return np.array([[1 - u, -K21, 0], [-LAM, LAM * (K21 + K31) - u, -LAM * K41],
                         [0, -MU * K31, MU * K41 - u]])
    u = np.sort(np.linalg.eigvals(printed(0.0)).real)
    assert np.allclose(u, [0.0, 3.804, 22.849], atol=1e-3)
    for us in u:
        cof = np.array([-K21 * (MU * K41 - us), -LAM * K41 * (1 - us), -K21 * LAM * K41])
        rel = np.linalg.norm(printed(us) @ cof) / (np.linalg.norm(printed(us)) * np.linalg.norm(cof))
        assert rel > 0.05
    # (2.6) as printed: cR1/J1 = 6.32e10 (1/(m s²)), corrected cR1²/J1 = 2.1287e9 rad²/s²
    assert C * R[0] / J1 == pytest.approx(6.3228e10, rel=1e-4)
    assert C * R[0] ** 2 / J1 == pytest.approx(2.12870e9, rel=1e-5)


def test_errata_series_coefficients():
    """(A.16) as printed vs the corrected double series (α = 0.5, a = 1, b = 4, t = 1)."""
    def zeta_series(t, al, wa2, w02, printed):
        with mpmath.workdps(30):
            s = mpmath.mpf(0)
            for k in range(60):
                for j in range(k + 1):
                    coef = (wa2 ** (k - j) / w02 ** j * (-1) ** j) if printed else (wa2 ** j * w02 ** (k - j))
                    s += (-1) ** k * mpmath.binomial(k, j) * coef * mpmath.mpf(t) ** (2 * k + 1 - al * j) \
                        / mpmath.gamma(2 * k + 2 - al * j)
            return float(s)

    assert zeta_series(1, 0.5, 1, 4, printed=False) == pytest.approx(0.307866176073, abs=1e-11)
    assert zeta_series(1, 0.5, 1, 4, printed=True) == pytest.approx(0.90994, abs=1e-5)
    from fracgear.solvers import series
    assert series.zeta(1.0, 0.5, 1.0, 4.0) == pytest.approx(0.307866176073, abs=1e-11)


def test_errata_table1_torque_and_stiffness():
    i = (Z[1] / Z[0]) * (Z[3] / Z[2])
    assert i == pytest.approx(5.4241, abs=1e-4)
    assert 100 * i == pytest.approx(542.4, abs=0.05)
    phi0 = np.array([1.0, R[0] / R[1], R[0] * R[2] / (R[1] * R[3])])
    acc = phi0 @ np.array([100.0, 0.0, -258.4]) / (phi0 @ M_HAND @ phi0)
    assert acc == pytest.approx(1.19e4, rel=5e-3)
    per_um = C * 1e-6                                          # N/µm
    assert per_um / 22.5 == pytest.approx(153.3, abs=0.1)       # N/µm per mm of face width
    assert per_um / 20.0 == pytest.approx(172.5, abs=0.1)
