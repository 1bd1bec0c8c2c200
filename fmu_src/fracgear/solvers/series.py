"""Responses of the fractional modal oscillator ξ'' + a·D^α ξ + b·ξ = f (Caputo, 0 ≤ α ≤ 1).

With D(p) = p² + a·p^α + b (a ≥ 0, b > 0) the public responses are inverse Laplace transforms
of p^m/D(p), vectorised over t ≥ 0:

    step_response = L⁻¹[1/(p·D)]  (m = −1; unit step load from rest; → 1/b)
    zeta          = L⁻¹[1/D]      (m = 0;  ζ(0) = 0)
    eta           = L⁻¹[p/D]      (m = 1;  η(0) = 1)
    eta_rate      = L⁻¹[p²/D − 1] (m = 2;  dη/dt; 0 at t = 0 for α < 1, −a for α = 1)

and modal_responses returns all four at once. Internally τ = √b·t and ã = a·b^{α/2−1}, so that
d(s) = s² + ã s^α + 1 and the response of order m is b^{(m−1)/2} times its dimensionless form
(the "natural unit" in which accuracies are quoted below).

Series (method="series"). Expanding 1/D in powers of 1/p gives, with q = 1 − m,

    f_q(τ) = Σ_k (−1)^k Σ_{j=0..k} C(k,j) ã^j τ^{2k+q−αj} / Γ(2k+q+1−αj)

(ζ: q = 1, η: q = 0, step: q = 2, η': q = −1, whose k = 0 term vanishes). It converges for all τ
but alternates: the terms reach the size of S(τ), the same sum with all signs positive, which grows
like e^{λτ} with λ² = ãλ^α + 1 (λ = 1 undamped). In float64 the rounding error stays below
ε_f·S(τ) with ε_f = 1e-15 (measured: ≤ 5e-16·S over α, ã, q), so float64 is used where
ε_f·S(τ) ≤ 1e-13, i.e. up to τ ≈ ln(1000)/λ. Elsewhere the terms are summed exactly with integer
mantissas of log2(S) + 100 bits (a software float ~40× faster than mpmath's mpf), group by group
in j with the recurrence in k, until the terms are below 1e-20. Its cost grows like (λτ)³: ~0.1 s
at λτ = 100, ~2 s at 300, ~30 s at 1000; beyond λτ = 1500 it refuses with ValueError.

Residues plus branch cut (method="stable"). For 0 < α < 1 and a > 0, D has exactly one pair of
zeros p*, p̄* on the principal sheet |arg p| < π: there is none on the cut (Im D = a r^α sin πα ≠ 0
there, on both banks) nor at 0, so their number cannot change with (α, a) and equals two as at
α = 0. Closing the Bromwich contour around the negative real axis, with p^α = r^α e^{±iπα} on the
two banks (written explicitly, never through a rounded e^{iπ}),

    L⁻¹[p^m/D](t) = 2 Re[p*^m e^{p* t} / D'(p*)]
                    + (a sin πα / π) ∫_0^∞ e^{−rt} (−r)^m r^α / |r² + a r^α e^{iπα} + b|² dr,

D'(p) = 2p + aα p^{α−1} (the cut term is −(1/π)∫ Im G(r e^{iπ}) e^{−rt} dr for G = p^m/D). For
the step response the time factor is integrated analytically, (e^{p*t} − 1)/p* and (1 − e^{−rt})/r,
so nothing is singular at r → 0 and no term cancels for large t. The pole is found by Newton in
ln s (light- and heavy-damping starting points, continuation in ã as fallback), refined to 40
digits in mpmath and checked to lie on the principal sheet; the phase Im p*·t is formed in
double-double (Dekker product), so it stays exact to ~1e-32·Im p*·t.

The cut integral is computed in x = ln(r/√b) with composite 12-point Gauss–Legendre panels whose
width is at most half the distance to the nearest singularity: the zeros of d on the two banks,
e^{2x} + ã e^{±iπα} e^{αx} + 1 = 0 with |Im x| < π/2 (the pole seen from the cut, and zeros on
the neighbouring sheets; found by Newton from a grid), and the half-lines Im x = ±π/2 beyond which
e^{−rt} grows. Each panel's Bernstein ellipse of parameter ≥ 5.8 is then free of singularities,
so a panel errs by ~5.8^{−24} ≈ 1e-18 of the integrand's size; when the pole pair approaches the
cut (heavy damping near α = 1) the panels grade geometrically towards it, and where the integrand
is sensitive (|d| < (ρ² + ãρ^α + 1)/4) nodes and weights are evaluated in mpmath, because there
both the rounding of the node and the cancellation in Re d cost a relative ε·|x|/v (v = distance
of the zero from the axis). The range is truncated where rigorous tail bounds fall below 1e-18.
Rules are cached per (α, a, b) and per bucket of ln τ of width 4, and each is checked against the
rule with every panel halved at 9 probe times (2e-15 relative); otherwise a finer rule is tried
and finally RuntimeError is raised, as it is when a zero lies too close to the axis for float64
nodes (α within ~1e-14 of 1; the response then equals the α = 1 one to O(1 − α)).

Closed forms: a = 0 or α = 0 give D = p² + (a + b), a cosine; α = 1 is viscous damping (Caputo is
continuous there): under-damped through the residues of p* = −a/2 + iω_d, critically and
over-damped through the real roots with expm1 so that nothing cancels near critical damping.

method="auto": closed forms where they apply, otherwise the float64 series where its error bound
ε_f·S(τ) ≤ 1e-13 (typically √b·t ≲ 2…6, less for heavy damping) and residues plus cut elsewhere.
Accuracy (against Talbot inversion, closed forms and an mpmath residue + cut quadrature): ≤ 1e-15
typical, ≤ 1e-13 worst in natural units, for √b·t from 0 to 1e4 and beyond (tested to 2e4,
step limit to 1e12). Times are limited to √b·t ≤ e^600.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mpmath
import numpy as np
import scipy.special
from numpy.typing import ArrayLike

__all__ = ["eta", "zeta", "step_response", "eta_rate", "modal_responses", "METHODS"]

METHODS = ("auto", "series", "stable")
_ORDERS = (-1, 0, 1, 2)          # m of p^m/D for (step_response, zeta, eta, eta_rate)
_EPS_SERIES = 1e-15               # relative rounding of the float64 series per unit of S(τ)
_TOL_SERIES = 1e-13               # accepted absolute error of the float64 series
_TARGET = 1e-20                   # extended-precision series: stop when the terms are below this
_SERIES_MAX = 1500.0              # largest λ√b·t for the extended-precision series (~1 min per value)
_TAIL = 1e-18                     # truncation error allowed at each end of the cut integral
_CHECK = 2e-15                    # allowed difference between the cut rule and its refinement
_LN_TAU_MAX = 600.0               # largest ln(√b·t) accepted (keeps ω·t and the quadrature finite)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)
_CHUNK = 256                     # time points per block of the quadrature matrix


# ----------------------------------------------------------------------------- validation
def _check_params(alpha, a, b, method):
    """Return (alpha, a, b) as floats or raise ValueError naming the parameter, value and range."""
    out = []
    for name, value, ok, rng in (("alpha", alpha, lambda v: 0.0 <= v <= 1.0, "[0, 1]"),
                                 ("a", a, lambda v: v >= 0.0, "[0, inf)"),
                                 ("b", b, lambda v: v > 0.0, "(0, inf)")):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} = {value!r} is not a number; valid range {rng}") from None
        if not (math.isfinite(v) and ok(v)):
            raise ValueError(f"{name} = {value!r} is out of range; valid range {rng}")
        out.append(v)
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is not valid; valid values {', '.join(METHODS)}")
    return tuple(out)


def _check_t(t):
    """Return t as a float64 array or raise ValueError for non-finite or negative times."""
    try:
        arr = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"t = {t!r} is not a number or array of numbers; valid range [0, inf)") from None
    bad = ~(np.isfinite(arr) & (arr >= 0.0))
    if bad.any():
        raise ValueError(f"t = {float(arr[bad].flat[0])!r} is out of range; valid range [0, inf)")
    return arr


# ----------------------------------------------------------------------------- public API
def step_response(t: ArrayLike, alpha: float, a: float, b: float, method: str = "auto") -> np.ndarray:
    """Response to a unit step load from rest, L⁻¹[1/(p·D(p))] = ∫_0^t ζ; tends to 1/b."""
    return _public(t, alpha, a, b, method, (-1,))[0]


def zeta(t: ArrayLike, alpha: float, a: float, b: float, method: str = "auto") -> np.ndarray:
    """Impulse response ζ = L⁻¹[1/D(p)] (free response to ξ̇(0) = 1); ζ(0) = 0."""
    return _public(t, alpha, a, b, method, (0,))[0]


def eta(t: ArrayLike, alpha: float, a: float, b: float, method: str = "auto") -> np.ndarray:
    """η = L⁻¹[p/D(p)] = dζ/dt; η(0) = 1."""
    return _public(t, alpha, a, b, method, (1,))[0]


def eta_rate(t: ArrayLike, alpha: float, a: float, b: float, method: str = "auto") -> np.ndarray:
    """dη/dt = L⁻¹[p²/D(p) − 1] = −L⁻¹[(a p^α + b)/D(p)]; 0 at t = 0 for α < 1, −a for α = 1."""
    return _public(t, alpha, a, b, method, (2,))[0]


def modal_responses(t: ArrayLike, alpha: float, a: float, b: float, method: str = "auto"
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(step_response, zeta, eta, eta_rate) on one time grid, sharing the pole and quadrature work."""
    return tuple(_public(t, alpha, a, b, method, _ORDERS))


def _public(t, alpha, a, b, method, orders):
    """Validate, evaluate the requested orders and return floats for scalar t, arrays otherwise."""
    alpha, a, b = _check_params(alpha, a, b, method)
    tt = _check_t(t)
    flat = tt.ravel()
    res = _evaluate(flat, alpha, a, b, method, orders)
    if tt.ndim == 0:
        return [float(r[0]) for r in res]
    return [r.reshape(tt.shape) for r in res]


def _evaluate(t, alpha, a, b, method, orders):
    """Responses of the given orders m at the 1-D times t (≥ 0): list of arrays."""
    if t.size and t.max() > 0 and math.log(b) / 2 + math.log(t.max()) > _LN_TAU_MAX:
        raise ValueError(f"t = {float(t.max())!r} is out of range for b = {b!r}; valid range "
                         f"0 ≤ √b·t ≤ e^{_LN_TAU_MAX:.0f}")
    out = {m: np.empty_like(t) for m in orders}
    zero = t == 0.0
    for m in orders:
        out[m][zero] = _value_at_zero(m, alpha, a)
    todo = ~zero
    closed = alpha == 1.0 or _cosine(alpha, a, b)
    if (method == "series" or (method == "auto" and not closed)) and todo.any():
        at = _scaled_damping(alpha, a, b)
        tau = math.sqrt(b) * t
        cand = todo & (tau <= _f64_tau_limit(alpha, at))
        if cand.any():                                  # float64 series where its error bound allows
            idx = np.flatnonzero(cand)
            ok = np.ones(idx.size, bool)
            vals = {}
            for m in orders:
                vals[m], err = _series_f64(tau[idx], 1 - m, alpha, at)
                ok &= err <= _TOL_SERIES
            for m in orders:
                out[m][idx[ok]] = vals[m][ok] * b ** ((m - 1) / 2)
            todo[idx[ok]] = False
    if method == "series" and todo.any():
        for i in np.flatnonzero(todo):
            for m in orders:
                out[m][i] = _series_mp(1 - m, alpha, a, b, float(t[i]))
        todo[:] = False
    if todo.any():
        idx = np.flatnonzero(todo)
        vals = _stable(t[idx], alpha, a, b)
        for m in orders:
            out[m][idx] = vals[m + 1]
    return [out[m] for m in orders]


def _value_at_zero(m, alpha, a):
    """Exact initial values: step 0, ζ 0, η 1, η' −a (α = 1) or 0 (α < 1)."""
    if m == 1:
        return 1.0
    if m == 2 and alpha == 1.0:
        return -a
    return 0.0


def _cosine(alpha, a, b):
    """True where D = p² + (a + b) to working precision: α = 0, a = 0 (or ã·sin πα underflows)."""
    return alpha == 0.0 or _scaled_damping(alpha, a, b) * math.sin(math.pi * alpha) == 0.0


def _scaled_damping(alpha, a, b):
    """ã = a·b^{α/2−1}, the damping coefficient in dimensionless time τ = √b·t."""
    return a * b ** (alpha / 2 - 1)


# ----------------------------------------------------------------------------- series
def _growth_rate(alpha, at):
    """λ ≥ 1 with λ² = ãλ^α + 1: S(τ), the series with all terms positive, grows like e^{λτ}."""
    lam = max(1.0, at ** (1 / (2 - alpha)))
    for _ in range(200):
        new = math.sqrt(at * lam ** alpha + 1.0)
        if abs(new - lam) <= 1e-15 * new:
            break
        lam = new
    return lam


@functools.lru_cache(maxsize=256)
def _f64_tau_limit(alpha, at):
    """Largest τ worth trying in float64: where the estimate e^{λτ} of S(τ) reaches the error budget."""
    return math.log(10 * _TOL_SERIES / _EPS_SERIES) / _growth_rate(alpha, at)


@functools.lru_cache(maxsize=256)
def _series_table(q, alpha, at, tau_max):
    """Coefficients of f_q as a matrix C[l, j] = c_{k0_j + l, j} and exponents e0_j = 2 k0_j + q − αj.

    f_q(τ) = Σ_j τ^{e0_j} Σ_l C[l, j] τ^{2l}; the table holds every k whose term group can exceed
    1e-20 for τ ≤ tau_max.
    """
    lt = math.log(max(tau_max, 1e-300))
    rows, k = [], 0
    peak = -math.inf
    while True:
        j = np.arange(k + 1)
        z = 2 * k + q + 1 - alpha * j
        coef = (-1.0) ** k * np.array([math.comb(k, int(i)) for i in j], float) \
            * float(at) ** j * scipy.special.rgamma(z)
        if q == -1 and k == 0:
            coef[:] = 0.0
        rows.append(coef)
        with np.errstate(divide="ignore"):
            size = np.max(np.log(np.abs(coef) + 1e-300) + (z - 1) * lt)
        peak = max(peak, size)
        if (size < math.log(1e-22) and size < peak) or k > 400:
            break
        k += 1
    K = len(rows) - 1
    e0 = np.empty(K + 1)
    C = np.zeros((K + 1, K + 1))
    for j in range(K + 1):
        k0 = 1 if (q == -1 and j == 0) else j
        e0[j] = 2 * k0 + q - alpha * j
        col = [rows[kk][j] for kk in range(k0, K + 1)]
        C[:len(col), j] = col
    if not np.all(np.isfinite(C)):
        return None
    return C, e0


def _series_f64(tau, q, alpha, at):
    """f_q(τ) in float64 with its error estimate ε_f·S(τ) (inf where the table overflows)."""
    tau_max = float(np.max(tau))
    # bucket the table size so that repeated calls reuse it
    table = _series_table(q, alpha, at, 2.0 ** math.ceil(math.log2(max(tau_max, 1e-8))))
    if table is None:
        return np.zeros_like(tau), np.full_like(tau, np.inf)
    C, e0 = table
    V = np.power((tau * tau)[:, None], np.arange(C.shape[0])[None, :])
    T = np.power(tau[:, None], e0[None, :])
    val = ((V @ C) * T).sum(axis=1)
    size = ((V @ np.abs(C)) * T).sum(axis=1)
    return val, _EPS_SERIES * size


def _series_mp(q, alpha, a, b, t):
    """b^{−q/2}·f_q(√b·t) with mantissas long enough for its largest term (see _series_sum)."""
    growth = _growth_rate(alpha, _scaled_damping(alpha, a, b)) * math.sqrt(b) * t
    if growth > _SERIES_MAX:
        raise ValueError(f"method='series' at t = {t!r} needs terms of size e^{growth:.0f} (cost grows like its "
                         f"cube; limit e^{_SERIES_MAX:.0f}); use method='stable' or 'auto'")
    bits = int(100 + growth / math.log(2))
    while True:
        total, biggest = _series_sum(q, alpha, a, b, t, bits)
        if biggest <= bits - 95:
            return total
        bits = biggest + 100


def _series_sum(q, alpha, a, b, t, bits):
    """f_q(√b·t)·b^{−q/2} and log2 of its largest term, in exact integer arithmetic.

    Each term is m·2^e with a `bits`-bit integer m (a software float, ~40× faster than mpf); the
    group j, k = j, j+1, … follows T_{k+1,j} = −T_{k,j} τ² (k+1) / ((k+1−j) z (z+1)),
    z = 2k+q+1−αj, starting from a term computed in mpmath; the sum is a fixed-point integer with
    110 fractional bits. Terms are added until they are below 1e-20 and decreasing, groups until
    two in a row stay below it.
    """
    log2_target = math.log2(_TARGET)
    with mpmath.workprec(bits + 30):
        tau = mpmath.sqrt(b) * t
        at = a * mpmath.power(b, mpmath.mpf(alpha) / 2 - 1)
        t2m, t2e = _mantissa(tau * tau, bits)
        one = 1 << bits
        al = int(mpmath.nint(mpmath.ldexp(alpha, bits)))
        tau2 = float(tau * tau)
        acc, biggest, quiet, j, atj = 0, -math.inf, 0, 0, mpmath.mpf(1)
        while True:
            k = 1 if (q == -1 and j == 0) else j
            z0 = 2 * k + q + 1 - mpmath.mpf(alpha) * j
            m, e = _mantissa((-1) ** k * mpmath.binomial(k, j) * atj * tau ** (z0 - 1) * mpmath.rgamma(z0), bits)
            group = -math.inf
            while True:
                size = abs(m).bit_length() + e if m else -math.inf
                group = max(group, size)
                sh = e + 110
                acc += (m << sh) if sh >= 0 else (m >> -sh)
                Z = ((2 * k + q + 1) << bits) - al * j
                m = -((m * t2m * (k + 1)) << bits) // ((k + 1 - j) * Z * (Z + one))
                e += t2e + bits
                n = abs(m).bit_length() - bits
                m, e = (m >> n, e + n) if n >= 0 else (m << -n, e + n)
                zf = 2 * k + q + 1 - alpha * j
                ratio = tau2 * (k + 1) / ((k + 1 - j) * zf * (zf + 1))
                k += 1
                if ratio < 0.5 and (abs(m).bit_length() + e if m else -math.inf) < log2_target:
                    break
            biggest = max(biggest, group)
            quiet = quiet + 1 if group < log2_target else 0
            if quiet >= 2 or a == 0.0:
                return float(mpmath.ldexp(acc, -110) * mpmath.power(b, -mpmath.mpf(q) / 2)), biggest
            j += 1
            atj *= at


def _mantissa(x, bits):
    """mpf x as (m, e) with x ≈ m·2^e and |m| < 2^bits."""
    sign, man, exp, bc = mpmath.mpf(x)._mpf_
    if not man:
        return 0, 0
    shift = bc - bits
    m = man >> shift if shift >= 0 else man << -shift
    return (-m if sign else m), exp + shift


# ----------------------------------------------------------------------------- stable: plans
@dataclass(frozen=True)
class _Plan:
    """Pole pair (or real roots) and branch-cut data of one (α, a, b)."""

    kind: str                  # "complex": pole pair p*, p̄* (+ cut if has_cut); "real": α = 1 over/critical
    sigma: float = 0.0         # Re p*
    omega_hi: float = 0.0      # Im p* = omega_hi + omega_lo (double-double)
    omega_lo: float = 0.0
    res: tuple = ()            # p*^m / D'(p*) for m = −1, 0, 1, 2
    lam_s: float = 0.0         # "real": slow root −b/(δ+γ) and half-difference γ of the roots
    gamma: float = 0.0
    has_cut: bool = False
    at: float = 0.0            # ã
    s_pole: complex = 0j       # dimensionless pole p*/√b
    singular: tuple = ()       # singularities of the cut integrand in x = ln(r/√b), |Im x| < π/2


def _split_mp(x):
    """mpf → (hi, lo) float pair with hi + lo = x to ~32 digits."""
    hi = float(x)
    return hi, float(x - hi)


def _complex_plan(p, dprime, **kw):
    """Plan for a pole p (mpc, Im p > 0) with D'(p) = dprime."""
    res = tuple(complex(p ** m / dprime) for m in _ORDERS)
    hi, lo = _split_mp(p.imag)
    return _Plan("complex", sigma=float(p.real), omega_hi=hi, omega_lo=lo, res=res, **kw)


@functools.lru_cache(maxsize=256)
def _plan(alpha, a, b):
    """Poles (and for 0 < α < 1, a > 0, the cut data) of D(p) = p² + a p^α + b."""
    with mpmath.workdps(40):
        A, B = mpmath.mpf(a), mpmath.mpf(b)
        if _cosine(alpha, a, b):                           # D = p² + (a + b)
            w = mpmath.sqrt(A + B)
            return _complex_plan(mpmath.mpc(0, w), mpmath.mpc(0, 2 * w))
        if alpha == 1.0:                                   # D = p² + a p + b: viscous damping
            delta = A / 2
            disc = B - delta ** 2
            if disc > 0:
                p = mpmath.mpc(-delta, mpmath.sqrt(disc))
                return _complex_plan(p, 2 * p + A)
            g = mpmath.sqrt(-disc)
            return _Plan("real", lam_s=float(-B / (delta + g)), gamma=float(g))
        at = _scaled_damping(alpha, a, b)
        s = _pole_newton(alpha, at)
        P = mpmath.findroot(lambda p: p ** 2 + A * p ** alpha + B, mpmath.sqrt(B) * mpmath.mpc(s))
        scale = abs(P) ** 2 + A * abs(P) ** alpha + B
        if not (P.imag > 0 and abs(P ** 2 + A * P ** alpha + B) < 1e-30 * scale):
            raise RuntimeError(f"pole of p² + a p^α + b not found for alpha={alpha!r}, a={a!r}, b={b!r}")
        dprime = 2 * P + A * alpha * P ** (alpha - 1)
        s_pole = complex(P / mpmath.sqrt(B))
        return _complex_plan(P, dprime, has_cut=True, at=at, s_pole=s_pole,
                             singular=_cut_singularities(alpha, at, s_pole))


def _pole_newton(alpha, at):
    """Zero s* of s² + ã s^α + 1 with 0 < arg s* < π, by Newton in u = ln s (principal sheet)."""
    def newton(u):
        for _ in range(100):
            e2, ea = np.exp(2 * u), at * np.exp(alpha * u)
            step = (e2 + ea + 1) / (2 * e2 + alpha * ea)
            u = u - step
            if not np.isfinite(u):
                return None
            if abs(step) < 1e-15 * max(1.0, abs(u)):
                return u
        return None

    seeds = [1j + 0.5 * at * np.exp(0.5j * np.pi * (alpha + 1)),        # light damping
             at ** (1 / (2 - alpha)) * np.exp(1j * np.pi / (2 - alpha))]  # heavy damping
    for s0 in seeds:
        u = newton(complex(np.log(s0)))
        if u is not None and 0 < u.imag < np.pi:
            return complex(np.exp(u))
    u = complex(np.log(1j))                                       # continuation in ã
    for x in np.linspace(0.0, 1.0, 201)[1:]:
        at_x = at * x
        for _ in range(30):
            e2, ea = np.exp(2 * u), at_x * np.exp(alpha * u)
            u = u - (e2 + ea + 1) / (2 * e2 + alpha * ea)
    if 0 < u.imag < np.pi:
        return complex(np.exp(u))
    raise RuntimeError(f"pole of s² + ã s^α + 1 not found (alpha={alpha!r}, ã={at!r})")


def _cos_sin_pi(alpha):
    """cos πα and sin πα without the rounding of πα near α = 1."""
    if alpha <= 0.5:
        return math.cos(math.pi * alpha), math.sin(math.pi * alpha)
    beta = 1.0 - alpha
    return -math.cos(math.pi * beta), math.sin(math.pi * beta)


def _cut_singularities(alpha, at, s_pole):
    """Zeros of d(e^x·e^{±iπα}-branch) = e^{2x} + ã e^{±iπα} e^{αx} + 1 with |Im x| < π/2 + 0.3.

    They are the poles of the cut integrand in x = ln(r/√b): the principal pole seen from the cut
    (x = ln s* − iπ), zeros on neighbouring sheets and their mirror images. Newton from a grid.
    """
    cpa, spa = _cos_sin_pi(alpha)
    c = at * complex(cpa, spa)
    seeds = [np.log(s_pole) - 1j * np.pi, (-np.log(at) + 1j * np.pi * (1 - alpha)) / alpha]
    grid = np.add.outer(np.arange(-40.0, 40.0, 1.0), 1j * np.array([-1.3, -0.5, 0.5, 1.3])).ravel()
    x = np.concatenate([np.array(seeds, complex), grid])
    with np.errstate(all="ignore"):
        for _ in range(60):
            e2, ea = np.exp(2 * x), c * np.exp(alpha * x)
            x = x - (e2 + ea + 1) / (2 * e2 + alpha * ea)
        e2, ea = np.exp(2 * x), c * np.exp(alpha * x)
        resid = np.abs(e2 + ea + 1) / (np.abs(e2) + np.abs(ea) + 1)
    ok = np.isfinite(x) & (resid < 1e-10) & (np.abs(x.imag) < np.pi / 2 + 0.3)
    roots = []
    for z in x[ok]:
        if all(abs(z - r) > 1e-8 * max(1.0, abs(z)) for r in roots):
            roots.append(complex(z))
    roots += [r.conjugate() for r in roots]
    return tuple(roots)


# ----------------------------------------------------------------------------- stable: cut rule
@dataclass(frozen=True)
class _CutRule:
    """Nodes r_j (in the units of t⁻¹) and weights W[j, m+1] of the cut integrals of order m."""

    r: np.ndarray
    W: np.ndarray
    w_step_sum: float          # Σ_j W[j, 0]: the "1" of (1 − e^{−rt})/r in the step response


def _panel_edges(singular, x_lo, x_hi, x_e, frac):
    """Panel edges on [x_lo, x_hi]: width ≤ frac × distance to the singular set, at most 2.

    The singular set is the zeros in `singular` plus the half-lines Im x = ±π/2, Re x ≥ x_e, where
    e^{−τ e^x} stops being bounded for the largest τ.
    """
    s = np.array(singular, complex)
    edges = [x_lo]
    x = x_lo
    while x < x_hi:
        d = math.pi / 2 if x >= x_e else math.hypot(x_e - x, math.pi / 2)
        if s.size:
            d = min(d, float(np.min(np.abs(x - s))))
        width = min(2.0, frac * d)
        if width < 8 * math.ulp(x):
            raise RuntimeError(f"branch-cut quadrature: a pole of the integrand lies {d:.2g} from the node "
                               f"x = {x:.6g}, too close to resolve with float64 nodes (pole pair on the cut, "
                               "α within ~1e-14 of 1, where the response equals the α = 1 one to O(1 − α))")
        x = min(x + width, x_hi)
        edges.append(x)
    return np.array(edges)


def _rule_from_edges(edges, alpha, at, b):
    """Gauss–Legendre nodes and order-m weights (including b^{(m−1)/2}) on the panels.

    The weight of order m at node x is w·(ã sin πα/π)·(−ρ)^m ρ^{α+1}/|d_+(ρ)|², ρ = e^x,
    d_+(ρ) = ρ² + ã ρ^α e^{iπα} + 1. Near a zero of d_+ close to the real axis (distance v) this
    factor varies on the scale v, so the float64 rounding of the node (ε·|x|) and the cancellation in
    Re d_+ both cost a relative ε·|x|·|ρ² + ãρ^α + 1|/|d_+|; there the nodes x = lo + h(1 + X_k) are
    formed and the weights evaluated in mpmath, which also makes adjacent panels tile exactly.
    """
    lo, hi = edges[:-1], edges[1:]
    h = (hi - lo) / 2
    x = (lo[:, None] + h[:, None] * (1 + _GL_X[None, :])).ravel()
    wx = (h[:, None] * _GL_W[None, :]).ravel()
    cpa, spa = _cos_sin_pi(alpha)
    rho = np.exp(x)
    ra = rho ** alpha
    d2 = (rho * rho + at * cpa * ra + 1.0) ** 2 + (at * spa * ra) ** 2
    size = rho * rho + at * ra + 1.0
    g = wx * (at * spa / math.pi) * rho * ra / d2
    G = np.stack([g * (-rho) ** m for m in _ORDERS], axis=1)
    near = np.flatnonzero(np.sqrt(d2) < 0.25 * size)
    if near.size:
        with mpmath.workdps(int(25 + math.log10(np.max(size[near] / np.sqrt(d2[near]))))):
            pref, phase = at * mpmath.sinpi(alpha) / mpmath.pi, mpmath.expjpi(alpha)
            for i in near:
                panel, k = divmod(int(i), _GL_X.size)
                half = (mpmath.mpf(hi[panel]) - lo[panel]) / 2
                r = mpmath.exp(lo[panel] + half * (1 + mpmath.mpf(_GL_X[k])))
                ra = r ** alpha
                gm = half * _GL_W[k] * pref * r * ra / abs(r * r + at * ra * phase + 1) ** 2
                G[i] = [float(gm * (-r) ** m) for m in _ORDERS]
                rho[i] = float(r)
    W = G * np.array([b ** ((m - 1) / 2) for m in _ORDERS])
    return _CutRule(r=math.sqrt(b) * rho, W=W, w_step_sum=float(W[:, 0].sum()))


def _range(plan, alpha, tau_min, tau_max):
    """x = ln ρ interval outside which each cut integral is below _TAIL for τ in [tau_min, tau_max]."""
    at = plan.at
    spa = _cos_sin_pi(alpha)[1]
    # ρ → 0: the integrands are ≤ ã sinπα/π · ρ^α·τ/|d|² (m = −1) or ρ^{α+m}/|d|², with
    # |d| ≥ 1 for α ≤ 1/2 and |d| ≥ sin πα otherwise; m = 0 and the step response dominate
    dmin2 = 1.0 if alpha <= 0.5 else spa ** 2
    lo = (_TAIL * math.pi * (1 + alpha) * dmin2 / (at * spa * max(tau_max, 1.0))) ** (1 / (1 + alpha))
    x_lo = math.log(min(lo, 1e-2))
    # ρ → ∞: |d|² ≥ ρ⁴/2 for ρ ≥ R0; bound ∫_R^∞ 2 ρ^{m+α−4} e^{−ρτ} dρ for each m
    R = max(3.0, (8 * at) ** (1 / (2 - alpha)))
    while True:
        worst = 0.0
        for m in _ORDERS:
            k = (3 - m) - alpha                      # integrand ≤ 2ρ^{−k−1}, k > 0 (exact for α → 1)
            if m == -1:                              # (1 − e^{−ρτ})/ρ ≤ 1/ρ
                bound = 2 * R ** -k / k
            else:
                bound = 2 * R ** (-k - 1) * min(R / k, 1 / tau_min) * math.exp(-R * tau_min)
            worst = max(worst, bound)
        if at * spa / math.pi * worst < _TAIL:
            break
        R *= 1.5
    return x_lo, math.log(R)


def _cut_sums(rule, t):
    """Cut integrals of the four orders at times t: array (4, n); the step one with 1 − e^{−rt}."""
    out = np.empty((4, t.size))
    order = np.argsort(t)
    for start in range(0, t.size, _CHUNK):
        idx = order[start:start + _CHUNK]
        tc = t[idx]
        keep = np.searchsorted(rule.r, 50.0 / tc[0], side="right")   # e^{−rt} < e^{−50} beyond
        E = np.exp(-np.outer(tc, rule.r[:keep]))
        S = E @ rule.W[:keep]
        out[:, idx] = S.T
    out[0] -= rule.w_step_sum       # W[:, 0] carries (−r)^{−1}: Σ W·(e^{−rt} − 1) = (1 − e^{−rt})/r form
    return out


@functools.lru_cache(maxsize=256)
def _cut_rule(alpha, a, b, lt_min, lt_max):
    """Verified cut rule for τ in [e^{lt_min}, e^{lt_max}] (lt_min, lt_max integers)."""
    plan = _plan(alpha, a, b)
    tau_min, tau_max = math.exp(lt_min), math.exp(lt_max)
    x_lo, x_hi = _range(plan, alpha, tau_min, tau_max)
    x_e = -math.log(tau_max) - 1.0
    probes = np.geomspace(tau_min, tau_max, 9) / math.sqrt(b)
    scale = np.array([b ** ((m - 1) / 2) for m in _ORDERS])[:, None]
    frac = 0.5
    for _ in range(4):
        edges = _panel_edges(plan.singular, x_lo, x_hi, x_e, frac)
        rule = _rule_from_edges(edges, alpha, plan.at, b)
        fine = _rule_from_edges(np.sort(np.concatenate([edges, (edges[:-1] + edges[1:]) / 2])),
                                alpha, plan.at, b)
        ref = _cut_sums(fine, probes)
        diff = np.abs(_cut_sums(rule, probes) - ref) / np.maximum(scale, np.abs(ref))
        if diff.max() <= _CHECK:
            return rule
        frac /= 2
    raise RuntimeError(
        f"branch-cut quadrature did not converge for alpha={alpha!r}, a={a!r}, b={b!r} "
        f"(pole {plan.s_pole!r}·√b, distance {math.pi - abs(np.angle(plan.s_pole)):.3g} rad from the cut; "
        f"refinement changed the result by {diff.max():.2g}); use method='series' for √b·t ≲ 100")


# ----------------------------------------------------------------------------- stable: evaluation
def _two_prod(x, y):
    """Dekker's exact product: x·y = p + e."""
    p = x * y
    xh = 134217729.0 * x
    xh = xh - (xh - x)
    yh = 134217729.0 * y
    yh = yh - (yh - y)
    xl, yl = x - xh, y - yh
    return p, ((xh * yh - p) + xh * yl + xl * yh) + xl * yl


def _stable(t, alpha, a, b):
    """Array (4, n) of (step, ζ, η, η') at positive times t from poles, cut and closed forms."""
    plan = _plan(alpha, a, b)
    if plan.kind == "real":
        return _real_roots(t, a, b, plan.lam_s, plan.gamma)
    p, e = _two_prod(plan.omega_hi, t)
    d = e + plan.omega_lo * t                           # Im p*·t = p + d in double-double
    cp, sp, cd, sd = np.cos(p), np.sin(p), np.cos(d), np.sin(d)
    c, s = cp * cd - sp * sd, sp * cd + cp * sd         # exact phase to ~1e-32·Im p*·t
    decay = 2 * np.exp(plan.sigma * t)
    out = np.empty((4, t.size))
    for i, r in enumerate(plan.res):
        out[i] = decay * (r.real * c - r.imag * s)
    out[0] -= 2 * plan.res[0].real                      # (e^{p*t} − 1)/p* in the step response
    if plan.has_cut:
        ln_tau = math.log(b) / 2 + np.log([t.min(), t.max()])
        lt_min = 4 * math.floor(ln_tau[0] / 4)          # rules for ln τ in buckets of width 4
        lt_max = max(4 * math.ceil(ln_tau[1] / 4), lt_min + 4)
        out += _cut_sums(_cut_rule(alpha, a, b, lt_min, lt_max), t)
    return out


def _real_roots(t, a, b, lam_s, gamma):
    """α = 1, critically or over-damped: roots λ_s = −b/(δ+γ), λ_f = λ_s − 2γ, written with expm1."""
    slow = np.exp(lam_s * t)
    phi = t if gamma == 0.0 else -np.expm1(-2 * gamma * t) / (2 * gamma)
    z = slow * phi                                       # ζ = (e^{λ_s t} − e^{λ_f t})/(λ_s − λ_f)
    et = slow * (lam_s * phi + np.exp(-2 * gamma * t))   # η = ζ'
    rate = -a * et - b * z                               # ζ'' = −a ζ' − b ζ
    step = (1.0 - et - a * z) / b                        # ∫ζ from ζ' + aζ + b∫ζ = 1
    return np.stack([step, z, et, rate])
