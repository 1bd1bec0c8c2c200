"""Sum-of-exponentials (diffusive) representation of the Caputo derivative.

For 0 < α < 1 the Caputo kernel has the exact spectral form

    t^{−α}/Γ(1−α) = (sin πα/π) ∫_0^∞ z^{α−1} e^{−z t} dz,

so D^α δ = ∫ μ(z) φ(z, t) dz with μ(z) = (sin πα/π) z^{α−1} and internal variables
φ' = −z φ + δ', φ(0) = 0 (the element relaxed at the start). Substituting z = e^x makes the
integrand smooth and analytic in the strip |Im x| < π/2, so the trapezoidal rule in x converges
like exp(−π²/h). All weights are positive: the discrete element is a passive generalized-Maxwell
ladder and stays dissipative.

What the band [z_lo, z_hi] leaves out is not dropped. The infinite trapezoid sum is continued
beyond the band in closed form (geometric series of the node weights), which keeps the band's
end corrections from spoiling the exponential convergence:
- the slow nodes z < z_lo act as a spring on δ − δ(0) (a node at z = 0), exact while z_lo·t ≪ 1;
- the fast nodes z > z_hi act as a dashpot on δ', exact for frequencies ≪ z_hi.
α = 0 reduces to the spring node alone (weight 1), α = 1 to the dashpot alone (coefficient 1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SOEKernel:
    """D^α δ ≈ dashpot·δ' + Σ_j weights[j]·φ_j with φ_j' = −rates[j]·φ_j + δ' (rates ≥ 0)."""

    alpha: float
    rates: np.ndarray    # z_j (1/s); rates[0] == 0 is the slow-part spring node when present
    weights: np.ndarray  # w_j (s^{−α}·s^{0}): positive
    dashpot: float       # coefficient of δ' (s^{1−α}), the fast part

    def laplace(self, p) -> np.ndarray:
        """Laplace symbol of the approximation, to compare with p^α."""
        p = np.asarray(p, dtype=complex)[..., None]
        return (self.dashpot * p[..., 0] + np.sum(self.weights * p / (p + self.rates), axis=-1))

    def kernel(self, t) -> np.ndarray:
        """Time-domain kernel Σ w_j e^{−z_j t} (the dashpot is a delta at t = 0 and not included)."""
        t = np.asarray(t, dtype=float)[..., None]
        return np.sum(self.weights * np.exp(-self.rates * t), axis=-1)


def soe_kernel(alpha: float, tolerance: float = 1e-6, *, fastest: float, horizon: float = 1e4) -> SOEKernel:
    """Positive-weight sum-of-exponentials for D^α with relative accuracy ~`tolerance`.

    fastest: the highest angular frequency (rad/s) that must be represented accurately (the
    highest natural frequency of the train); horizon: the longest time (s) for which the slow
    part must be exact. The node spacing follows the trapezoid error exp(−π²/h); the band is
    wide enough that the spring and dashpot lumps err by less than `tolerance` inside
    [1/horizon, fastest].
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha = {alpha!r} is out of range; valid range [0, 1]")
    if not 0.0 < tolerance < 1.0:
        raise ValueError(f"tolerance = {tolerance!r} is out of range; valid range (0, 1)")
    if alpha == 0.0:
        return SOEKernel(0.0, np.zeros(1), np.ones(1), 0.0)
    if alpha == 1.0:
        return SOEKernel(1.0, np.zeros(0), np.zeros(0), 1.0)
    s = math.sin(math.pi * alpha) / math.pi
    tol = tolerance / 10.0
    h = math.pi ** 2 / math.log(1.0 / tol)
    # slow lump: relative error ~ (z_lo/ω)^{1+α}; fast lump: ~ (ω/z_hi)^{2−α}
    z_lo = tol ** (1.0 / (1.0 + alpha)) / horizon
    z_hi = fastest * tol ** (-1.0 / (2.0 - alpha))
    n = max(2, math.ceil(math.log(z_hi / z_lo) / h))
    x = math.log(z_lo) + h * (np.arange(n) + 0.5)
    # Σ_{k≥1} s·h·e^{α(x_0 − kh)}·1  and  Σ_{k≥1} s·h·e^{(α−1)(x_{n−1} + kh)}·p: the sum's own tails
    spring = s * h * math.exp(alpha * (x[0] - h)) / -math.expm1(-alpha * h)
    dashpot = s * h * math.exp((alpha - 1.0) * (x[-1] + h)) / -math.expm1((alpha - 1.0) * h)
    rates = np.concatenate(([0.0], np.exp(x)))
    weights = np.concatenate(([spring], s * h * np.exp(alpha * x)))
    return SOEKernel(alpha, rates, weights, dashpot)
