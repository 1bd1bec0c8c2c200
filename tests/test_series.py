"""Tests of fracgear.solvers.series against references computed here with mpmath, independently of the module.

References: mpmath's Talbot inversion of p^m/D(p) (accepted only where two degrees agree), closed forms
at α = 0 and α = 1, an mpmath residue + branch-cut quadrature written here for large √b·t (where Talbot
would need thousands of nodes), the printed reference values, and consistency (η' by differences,
∫ζ by quadrature, the t → ∞ limit of the step response). Errors are measured in the natural unit of
each response, b^{(m−1)/2} for L⁻¹[p^m/D]; tolerances are stated at each assertion.
"""
import functools
import math
import time

import mpmath as mp
import numpy as np
import pytest
import scipy.integrate

from fracgear.solvers import series

NAMES = ("step_response", "zeta", "eta", "eta_rate")
ORDER = {"step_response": -1, "zeta": 0, "eta": 1, "eta_rate": 2}
FUNCS = {name: getattr(series, name) for name in NAMES}

# ω of the two elastic modes of the Table 1 train; a = κ ω^2 with κ·ω1^α = 0.05
W1, W2 = 2 * math.pi * 5632.8, 2 * math.pi * 10513.1
TABLE1 = [(0.5, 0.05 * W1 ** -0.5 * W ** 2, W ** 2) for W in (W1, W2)]


def unit(name, b):
    """Natural size of a response: b^{(m−1)/2}."""
    return b ** ((ORDER[name] - 1) / 2)


# ----------------------------------------------------------------------------- references
def transform(name, alpha, a, b):
    """Laplace transform of the response (η' as −(a p^α + b)/D, which has no delta part)."""
    def D(p):
        return p ** 2 + a * p ** alpha + b

    return {"step_response": lambda p: 1 / (p * D(p)),
            "zeta": lambda p: 1 / D(p),
            "eta": lambda p: p / D(p),
            "eta_rate": lambda p: -(a * p ** alpha + b) / D(p)}[name]


def pole(alpha, a, b):
    """Zero of p² + a p^α + b with 0 < arg p < π (mpmath, light- and heavy-damping starting points)."""
    A, B, al = mp.mpf(a), mp.mpf(b), mp.mpf(alpha)
    def D(p):
        return p ** 2 + A * p ** al + B

    at = A * B ** (al / 2 - 1)
    for seed in (1j + at / 2 * mp.expjpi((al + 1) / 2), at ** (1 / (2 - al)) * mp.expjpi(1 / (2 - al))):
        p = mp.findroot(D, mp.sqrt(B) * seed)
        if 0 < mp.arg(p) < mp.pi and abs(D(p)) < mp.mpf(10) ** (8 - mp.mp.dps) * (abs(p) ** 2 + B):
            return p
    raise AssertionError("pole not found")


@functools.cache
def talbot(name, alpha, a, b, t, degree=None):
    """Fixed-Talbot inversion at two degrees; the value is used only if they agree to 1e-16.

    The contour reaches Im p ≈ 0.8·degree/t; a degree below ~1.3·Im p*·t drops the oscillating pole
    pair silently (both degrees then agree on a wrong value), so the default is 3·Im p*·t + 60.
    """
    F = transform(name, alpha, a, b)
    with mp.workdps(30):
        degree = degree or int(3 * pole(alpha, a, b).imag * t) + 60
        v1 = mp.invertlaplace(F, t, method="talbot", degree=degree)
        v2 = mp.invertlaplace(F, t, method="talbot", degree=degree * 4 // 3)
    assert abs(v1 - v2) <= 1e-16 * unit(name, b), "Talbot settings disagree: reference unusable"
    return float(v2)


def residue_cut(name, alpha, a, b, t):
    """Pole pair on the principal sheet plus branch-cut integral, in mpmath (moderate damping only)."""
    m = ORDER[name]
    with mp.workdps(30):
        A, B, al, t = mp.mpf(a), mp.mpf(b), mp.mpf(alpha), mp.mpf(t)
        p = pole(alpha, a, b)
        dD = 2 * p + A * al * p ** (al - 1)
        if m == -1:
            res = 2 * mp.re((mp.exp(p * t) - 1) / (p * dD))

            def f(r):
                return -mp.expm1(-r * t) * r ** (al - 1) / abs(r ** 2 + A * r ** al * mp.expjpi(al) + B) ** 2
        else:
            res = 2 * mp.re(p ** m * mp.exp(p * t) / dD)

            def f(r):
                return mp.exp(-r * t) * (-r) ** m * r ** al / abs(r ** 2 + A * r ** al * mp.expjpi(al) + B) ** 2

        pts = sorted({mp.mpf(0), *(x / t for x in (0.1, 1, 10, 50)),
                      *(abs(p) * mp.mpf(2) ** k for k in range(-3, 4)),
                      *(mp.sqrt(B) * mp.mpf(10) ** k for k in range(-20, 7, 2))})
        cut = mp.quad(f, pts) + mp.quad(f, [pts[-1], mp.inf])
        return float(res + A * mp.sinpi(al) / mp.pi * cut)


def closed_form(name, alpha, a, b, t):
    """α = 0 (or a = 0): cosine with ω² = a + b; α = 1: viscous damping, any damping ratio."""
    with mp.workdps(40):
        A, B, t = mp.mpf(a), mp.mpf(b), mp.mpf(t)
        if alpha == 0 or a == 0:
            w = mp.sqrt(A + B)
            zeta, eta = lambda s: mp.sin(w * s) / w, lambda s: mp.cos(w * s)
            step = (1 - mp.cos(w * t)) / w ** 2
        else:
            d = A / 2
            wd = mp.sqrt(mp.mpc(B - d * d))

            def free(T0, V0, s):     # e^{−δt}[T0 cos ω_d t + (Ṫ0 + δT0)/ω_d sin ω_d t]
                if wd == 0:
                    return mp.exp(-d * s) * (T0 + (V0 + d * T0) * s)
                return mp.re(mp.exp(-d * s) * (T0 * mp.cos(wd * s) + (V0 + d * T0) / wd * mp.sin(wd * s)))

            def zeta(s):                                     # L⁻¹[1/D]
                return free(0, 1, s)

            def eta(s):                                      # L⁻¹[p/D] = L⁻¹[(p + a)/D] − aζ
                return free(1, 0, s) - A * zeta(s)

            if wd == 0:                                      # 1/(p (p + δ)²)
                step = (1 - mp.exp(-d * t) * (1 + d * t)) / d ** 2
            else:                                            # partial fractions at p = 0, p1, p2
                p1, p2 = -d + 1j * wd, -d - 1j * wd
                step = mp.re(1 / B + mp.exp(p1 * t) / (p1 * (p1 - p2)) + mp.exp(p2 * t) / (p2 * (p2 - p1)))
        return float({"zeta": lambda: zeta(t), "eta": lambda: eta(t), "step_response": lambda: step,
                      "eta_rate": lambda: mp.diff(eta, t)}[name]())


def assert_close(got, ref, name, b, tol, what=""):
    err = abs(got - ref) / unit(name, b)
    assert err <= tol, f"{name}{what}: got {got!r}, reference {ref!r}, error {err:.2e} > {tol:g} (units b^((m-1)/2))"


# ----------------------------------------------------------------------------- printed values
@pytest.mark.parametrize("method", series.METHODS)
def test_printed_reference_values(method):
    """α = 0.5, a = 1, b = 4 (design notes); printed to 12 decimals, so |error| ≤ 5e-13 + rounding."""
    args = (0.5, 1.0, 4.0)
    for f, t, ref in ((series.zeta, 1, 0.307866176073), (series.eta, 1, -0.557049149512),
                      (series.zeta, 5, -0.131091642911), (series.eta, 10, -0.074601035876)):
        assert abs(f(t, *args, method=method) - ref) <= 1e-12


# ----------------------------------------------------------------------------- Talbot references
TALBOT_CASES = [
    ((0.5, 1.0, 4.0), (0.05, 3.0, 12.0)),
    ((0.3, 0.05, 1.0), (0.5, 25.0)),
    ((0.9, 3.0, 1.0), (0.2, 9.0)),
    ((0.1, 2.0, 1.0), (1.0, 20.0)),
    ((0.7, 0.2, 5e8), (1e-5, 1e-3)),
    ((0.99, 20.0, 1.0), (0.3, 10.0)),      # pole pair 0.031 rad from the cut
    ((0.999, 100.0, 1.0), (0.5, 60.0)),    # pole pair 0.003 rad from the cut
    (TABLE1[0], (3e-5, 4e-4)),
]


@pytest.mark.parametrize("params,times", TALBOT_CASES)
@pytest.mark.parametrize("method", ["auto", "stable"])
def test_against_talbot(params, times, method):
    """All four responses vs Talbot inversion, 1e-13 in natural units."""
    alpha, a, b = params
    t = np.array(times)
    got = series.modal_responses(t, alpha, a, b, method=method)
    for name, values in zip(NAMES, got):
        for ti, v in zip(times, values):
            assert_close(v, talbot(name, alpha, a, b, ti), name, b, 1e-13, f" at t={ti}")


# ----------------------------------------------------------------------------- closed forms
CLOSED = [(0.0, 0.7, 2.0), (0.5, 0.0, 3.0), (1.0, 0.3, 4.0),     # cosine, undamped, underdamped
          (1.0, 4.0, 4.0),                                         # critical: a²/4 = b
          (1.0, 5.0, 1.0), (1.0, 1e3, 1.0)]                        # overdamped, strongly overdamped


@pytest.mark.parametrize("params", CLOSED)
def test_closed_forms(params):
    """α = 0, a = 0, α = 1 (soft, critical, strong damping) vs closed forms up to √b·t = 1e4, 1e-13."""
    alpha, a, b = params
    tau = np.array([0.0, 1e-3, 0.4, 3.0, 17.0, 150.0, 2345.6, 1e4])
    t = tau / math.sqrt(b)
    for method in ("auto", "stable"):
        got = series.modal_responses(t, alpha, a, b, method=method)
        for name, values in zip(NAMES, got):
            for ti, v in zip(t, values):
                assert_close(v, closed_form(name, alpha, a, b, ti), name, b, 1e-13, f" ({method}) at t={ti}")


def test_series_at_closed_forms():
    """The double series reproduces the closed forms too (√b·t ≤ 20, 1e-12)."""
    for alpha, a, b in CLOSED[:4]:
        for tau in (0.5, 6.0, 20.0):
            t = tau / math.sqrt(b)
            for name in NAMES:
                assert_close(FUNCS[name](t, alpha, a, b, method="series"), closed_form(name, alpha, a, b, t),
                             name, b, 1e-12)


def test_continuity_at_alpha_one():
    """Caputo is continuous at α = 1: α = 1 − 1e-9 (pole pair 3e-9 rad from the cut) within 1e-7 of α = 1."""
    t = np.array([0.1, 1.0, 5.0, 40.0])
    for a in (0.5, 2.0, 10.0):              # under-, critically and over-damped at α = 1
        near = np.array(series.modal_responses(t, 1 - 1e-9, a, 1.0))
        at1 = np.array(series.modal_responses(t, 1.0, a, 1.0))
        assert np.max(np.abs(near - at1)) <= 1e-7


# ----------------------------------------------------------------------------- series vs stable
@pytest.mark.parametrize("params", [(0.5, 1.0, 4.0), (0.3, 0.05, 1.0), (0.1, 2.0, 1.0), (0.7, 0.2, 5e8)])
def test_series_matches_stable(params):
    """Extended-precision series vs residues + cut for √b·t ≤ 100: 1e-12 (both are ~1e-15)."""
    alpha, a, b = params
    t = np.array([0.5, 2.0, 7.0, 20.0, 55.0, 100.0]) / math.sqrt(b)
    ser = series.modal_responses(t, alpha, a, b, method="series")
    sta = series.modal_responses(t, alpha, a, b, method="stable")
    for name, s1, s2 in zip(NAMES, ser, sta):
        assert np.max(np.abs(s1 - s2)) / unit(name, b) <= 1e-12, name


# ----------------------------------------------------------------------------- large √b·t
@pytest.mark.parametrize("params,taus", [
    ((0.3, 0.05, 1.0), (1000.0,)),          # lightly damped, √b·t = 1000
    ((0.6, 0.4, 9.0), (1e4,)),
    (TABLE1[0], (1.06e4,)),
    (TABLE1[1], (2e4,)),
])
def test_large_times(params, taus):
    """Residues + cut vs an mpmath residue + cut quadrature written here: 1e-13 up to √b·t = 2e4."""
    alpha, a, b = params
    t = np.array(taus) / math.sqrt(b)
    got = series.modal_responses(t, alpha, a, b)
    for name, values in zip(NAMES, got):
        for ti, v in zip(t, values):
            assert_close(v, residue_cut(name, alpha, a, b, ti), name, b, 1e-13, f" at t={ti}")


@pytest.mark.slow
def test_lightly_damped_talbot_at_300():
    """The lightly damped case at √b·t = 300 against Talbot (degrees 600 and 800, ~20 s)."""
    alpha, a, b = 0.3, 0.05, 1.0
    ref = talbot("zeta", alpha, a, b, 300.0, degree=600)
    assert_close(series.zeta(300.0, alpha, a, b), ref, "zeta", b, 1e-13)


def test_step_response_limit():
    """step → 1/b: exponentially for α = 1; for 0 < α < 1 like 1/b − a t^{−α}/(b² Γ(1−α)) (rel. 1e-3)."""
    assert abs(series.step_response(400.0, 1.0, 0.5, 4.0) - 0.25) <= 1e-15
    for alpha, a, b in ((0.5, 1.0, 4.0), (0.3, 0.05, 1.0), (0.8, 2.0, 3.0)):
        t = 1e12 / math.sqrt(b)
        dev = series.step_response(t, alpha, a, b) - 1 / b
        asym = -a * t ** -alpha / (b ** 2 * math.gamma(1 - alpha))
        assert abs(dev / asym - 1) <= 1e-3


# ----------------------------------------------------------------------------- consistency
@pytest.mark.parametrize("params", [(0.5, 1.0, 4.0), (0.3, 0.05, 1.0), (0.99, 20.0, 1.0), TABLE1[0]])
def test_derivatives_and_integral(params):
    """η' by 5-point differences (1e-9), ζ' = η (1e-9), ∫_0^t ζ = step_response by quadrature (1e-12)."""
    alpha, a, b = params
    w = math.sqrt(b)
    h = 1e-3 / w
    for t in np.array([0.7, 4.0, 33.0]) / w:
        grid = t + h * np.array([-2, -1, 1, 2])
        for f, df, name in ((series.eta, series.eta_rate, "eta_rate"), (series.zeta, series.eta, "eta")):
            y = f(grid, alpha, a, b)
            num = (y[0] - 8 * y[1] + 8 * y[2] - y[3]) / (12 * h)
            assert_close(df(t, alpha, a, b), num, name, b, 1e-9, f" vs differences at t={t}")
        # adaptive quad on [0, 0.5/√b] (ζ ~ t − a t^{3−α}/Γ(4−α) is not smooth at 0), then 40-point
        # Gauss–Legendre on pieces of at most half a radian, where ζ is analytic
        t0 = min(t, 0.5 / w)
        integral = scipy.integrate.quad(lambda s: series.zeta(s, alpha, a, b), 0.0, t0,
                                        epsabs=1e-15 / b, epsrel=1e-13)[0]
        edges = np.linspace(t0, t, 2 + int(2 * (t - t0) * w))
        integral += sum(scipy.integrate.fixed_quad(lambda s: series.zeta(s, alpha, a, b), lo, hi, n=40)[0]
                        for lo, hi in zip(edges[:-1], edges[1:]))
        assert_close(series.step_response(t, alpha, a, b), integral, "step_response", b, 1e-12, f" at t={t}")


def test_initial_values():
    """Exact values at t = 0: step 0, ζ 0, η 1, η' 0 (α < 1) or −a (α = 1)."""
    for alpha, a, b in ((0.5, 1.0, 4.0), (1.0, 0.3, 2.0), (0.0, 1.0, 1.0)):
        for method in series.METHODS:
            s, z, e, r = series.modal_responses(0.0, alpha, a, b, method=method)
            assert (s, z, e, r) == (0.0, 0.0, 1.0, -a if alpha == 1.0 else 0.0)


def test_auto_matches_stable_across_switch():
    """auto (float64 series for small √b·t) agrees with stable on both sides of the switch: 1e-13."""
    for alpha, a, b in ((0.5, 1.0, 4.0), (0.9, 3.0, 1.0), (0.2, 0.01, 2.0)):
        t = np.linspace(0, 12, 241) / math.sqrt(b)
        auto = series.modal_responses(t, alpha, a, b)
        stable = series.modal_responses(t, alpha, a, b, method="stable")
        for name, x, y in zip(NAMES, auto, stable):
            assert np.max(np.abs(x - y)) / unit(name, b) <= 1e-13, name


# ----------------------------------------------------------------------------- API
def test_shapes_and_types():
    """Scalar t gives float, arrays keep their shape; modal_responses equals the single functions."""
    assert isinstance(series.eta(1.0, 0.5, 1.0, 4.0), float)
    assert isinstance(series.zeta(2, 0.5, 1, 4), float)
    t = np.linspace(0, 3, 12).reshape(3, 4)
    together = series.modal_responses(t, 0.5, 1.0, 4.0)
    assert isinstance(together, tuple) and len(together) == 4
    for name, arr in zip(NAMES, together):
        assert arr.shape == (3, 4) and arr.dtype == np.float64
        assert np.max(np.abs(FUNCS[name](t, 0.5, 1.0, 4.0) - arr)) <= 1e-13


@pytest.mark.parametrize("kwargs,word", [
    (dict(alpha=1.5), "alpha"), (dict(alpha=-0.1), "alpha"), (dict(alpha=float("nan")), "alpha"),
    (dict(a=-1.0), "a ="), (dict(a=float("inf")), "a ="), (dict(b=0.0), "b ="), (dict(b=-2.0), "b ="),
    (dict(t=-1.0), "t ="), (dict(t=[0.0, float("nan")]), "t ="), (dict(t="x"), "t ="),
    (dict(method="talbot"), "method"), (dict(t=1e300), "t ="),
])
def test_validation(kwargs, word):
    """Bad inputs raise ValueError naming the parameter, its value and the valid range."""
    args = dict(t=1.0, alpha=0.5, a=1.0, b=4.0)
    args.update(kwargs)
    for f in (*FUNCS.values(), series.modal_responses):
        with pytest.raises(ValueError, match=word) as info:
            f(**args)
        assert "valid" in str(info.value)


def test_unverifiable_quadrature_raises(monkeypatch):
    """If the branch-cut rule cannot be verified a RuntimeError is raised instead of a value."""
    monkeypatch.setattr(series, "_CHECK", 0.0)
    series._cut_rule.cache_clear()
    try:
        with pytest.raises(RuntimeError, match="branch-cut quadrature"):
            series.zeta(50.0, 0.55, 0.123, 1.0, method="stable")
    finally:
        series._cut_rule.cache_clear()


def test_modal_responses_speed():
    """1e4 time points of a Table 1 mode (√b·t up to 3.5e4) in well under a second after warm-up."""
    alpha, a, b = TABLE1[0]
    t = np.linspace(0.0, 1.0, 10001)
    series.modal_responses(t, alpha, a, b)
    start = time.perf_counter()
    out = series.modal_responses(t, alpha, a, b)
    assert time.perf_counter() - start < 0.5
    assert all(np.all(np.isfinite(x)) for x in out)
