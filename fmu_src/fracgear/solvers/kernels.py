"""Sum-of-exponentials (diffusive) representation of the Caputo derivative.

For 0 < α < 1 the Caputo kernel has the exact spectral form

    t^{−α}/Γ(1−α) = (sin πα/π) ∫_0^∞ z^{α−1} e^{−z t} dz,

so D^α δ = ∫ μ(z) φ(z, t) dz with μ(z) = (sin πα/π) z^{α−1} and internal variables
φ' = −z φ + δ', φ(0) = 0 (the element relaxed at the start). Substituting z = e^x makes the
integrand smooth and analytic in the strip |Im x| < π/2, so the trapezoidal rule in x converges
like exp(−π²/h). All weights are positive: the discrete element is a passive generalized-Maxwell
ladder and stays dissipative.

What the band [z_lo, z_hi] leaves out is not dropped. The trapezoid sum continues beyond the
band as geometric tails of nodes; each tail is condensed into a Gauss–Radau rule of a few nodes
(positive weights, exact for the first 2m moments of the tail):
- the slow tail (z < z_lo) into a spring on δ − δ(0) (the Radau node at z = 0, kept as the scalar
  `spring`, not as a state: it would only duplicate δ's own integrator) plus m slow nodes, so its
  symbol errs by O((z_lo/|p|)^{2m+1});
- the fast tail (z > z_hi) into a dashpot on δ' (a node at 1/z = 0) plus m fast nodes, erring by
  O((|p|/z_hi)^{2m+1}).
Condensing the fast tail keeps the fastest rate near z_hi, so the exact step stays well
conditioned; without it the band must reach z ~ 1e13 and the matrix exponential loses digits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SOEKernel:
    """D^α δ ≈ spring·(δ − δ(0)) + dashpot·δ' + Σ_j weights[j]·φ_j, φ_j' = −rates[j]·φ_j + δ', φ_j(0) = 0.

    All rates are > 0: the zero-rate (slow) part is the scalar spring, not an internal variable.
    """

    alpha: float
    spring: float        # coefficient of δ − δ(0) (s^{−α}), the slow part
    rates: np.ndarray    # z_j (1/s), all > 0
    weights: np.ndarray  # w_j (s^{−α}): positive
    dashpot: float       # coefficient of δ' (s^{1−α}), the fast part

    def laplace(self, p) -> np.ndarray:
        """Laplace symbol of the approximation, to compare with p^α."""
        p = np.asarray(p, dtype=complex)
        return (self.spring + self.dashpot * p
                + np.sum(self.weights * p[..., None] / (p[..., None] + self.rates), axis=-1))

    def kernel(self, t) -> np.ndarray:
        """Time-domain kernel spring + Σ w_j e^{−z_j t} (the dashpot is a delta at t = 0, not included)."""
        t = np.asarray(t, dtype=float)
        return self.spring + np.sum(self.weights * np.exp(-self.rates * t[..., None]), axis=-1)


RADAU_NODES = 3         # nodes of each condensed tail of the kernel
HORIZON = 1e4           # s: the default longest time for which the slow part is exact
ALPHA_EDGE_0 = 1e-100   # α below this: the α = 0 kernel (a spring on δ − δ(0))
ALPHA_EDGE_1 = 2e-9     # 1 − α below this: the α = 1 kernel (a dashpot)


def _radau_at_zero(x, v, m):
    """m-node Gauss–Radau rule with a fixed node at 0 for the measure Σ v_k δ(x − x_k), x_k > 0.

    Gauss rule (Lanczos on diag(x) with full reorthogonalisation) for the measure x·v, whose
    weights divided by the nodes are the free Radau weights; the fixed node takes the rest of
    the mass. Returns (weight at 0, nodes, weights), all weights positive.
    """
    u = x * v
    q = np.sqrt(u / u.sum())
    Q = [q]
    diag, off = [], []
    for j in range(m):
        w = x * Q[-1]
        diag.append(Q[-1] @ w)
        for qq in Q:
            w -= (qq @ w) * qq
        if j < m - 1:
            off.append(np.linalg.norm(w))
            Q.append(w / off[-1])
    nodes, vecs = np.linalg.eigh(np.diag(diag) + np.diag(off, 1) + np.diag(off, -1))
    weights = u.sum() * vecs[0] ** 2 / nodes
    return v.sum() - weights.sum(), nodes, weights


def soe_kernel(alpha: float, tolerance: float = 1e-6, *, fastest: float, horizon: float = HORIZON) -> SOEKernel:
    """Positive-weight sum-of-exponentials for D^α with relative accuracy ~`tolerance`.

    fastest: the highest angular frequency (rad/s) that must be represented accurately (the
    highest natural frequency of the train); horizon: the longest time (s) for which the slow
    part must be exact. The node spacing follows the trapezoid error exp(−π²/h); the band is
    wide enough that the condensed tails err by less than `tolerance` inside [1/horizon, fastest].
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha = {alpha!r} is out of range; valid range [0, 1]")
    if not 0.0 < tolerance < 1.0:
        raise ValueError(f"tolerance = {tolerance!r} is out of range; valid range (0, 1)")
    # Near the ends the construction loses accuracy (the tails' sums cancel: relative error ~6e-17/(1 − α)
    # near 1; underflow for subnormal α near 0), while the limiting kernel errs by only ~11·(1 − α)
    # resp. ~25·α over [1/horizon, fastest]: use the limit there (worst case ~3e-8 at 1 − α = 2e-9).
    if alpha < ALPHA_EDGE_0:
        return SOEKernel(alpha, 1.0, np.zeros(0), np.zeros(0), 0.0)
    if alpha > 1.0 - ALPHA_EDGE_1:
        return SOEKernel(alpha, 0.0, np.zeros(0), np.zeros(0), 1.0)
    s = math.sin(math.pi * alpha) / math.pi
    tol = tolerance / 10.0
    h = math.pi ** 2 / math.log(1.0 / tol)
    m = RADAU_NODES
    z_lo = tol ** (1.0 / (2 * m + 1)) / horizon
    z_hi = fastest * tol ** (-1.0 / (2 * m + 1))
    n = max(2, math.ceil(math.log(z_hi / z_lo) / h))
    x = math.log(z_lo) + h * (np.arange(n) + 0.5)
    # the trapezoid nodes beyond the band, k = 1..K, and the geometric remainder past K
    k = np.arange(1, math.ceil(80.0 / h) + 1)
    x_slow, x_fast = x[0] - h * k, x[-1] + h * k
    w_slow = s * h * np.exp(alpha * x_slow)
    v_fast = s * h * np.exp((alpha - 1.0) * x_fast)  # w/z of the fast nodes
    rest_slow = w_slow[-1] * math.exp(-alpha * h) / -math.expm1(-alpha * h)
    rest_fast = v_fast[-1] * math.exp((alpha - 1.0) * h) / -math.expm1((alpha - 1.0) * h)
    spring, z_s, w_s = _radau_at_zero(np.exp(x_slow), w_slow, m)
    dashpot, y_f, v_f = _radau_at_zero(np.exp(-x_fast), v_fast, m)
    rates = np.concatenate((z_s, np.exp(x), 1.0 / y_f))
    weights = np.concatenate((w_s, s * h * np.exp(alpha * x), v_f / y_f))
    return SOEKernel(alpha, float(spring + rest_slow), rates, weights, float(dashpot + rest_fast))
