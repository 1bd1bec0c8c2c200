"""The reference solver: Newmark with a product-trapezoid fractional integral over the whole history."""
from __future__ import annotations

import math

import numpy as np
import scipy.special

from .base import Stepper


class ReferenceStepper(Stepper):
    """Full-history reference: Newmark average acceleration + product-trapezoid fractional integral.

    D^α δ = I^{1−α}[δ'] with δ' = Gᵀω known at every step; I^β of the piecewise-linear
    interpolant of δ' is integrated exactly (product trapezoid rule). Each step solves the 3×3
    implicit system for the new acceleration. The torque is held over the step: the trapezoid
    rule averages the accelerations just after t_n (with the new τ, from the state at t_n) and at
    t_{n+1}, so a torque step is not averaged with the previous torque. The weights depend on the
    step count, so the step size must stay constant. Cost O(n) per step, O(N²) in all; second
    order for step-held loads.
    """

    solver = "reference"

    def __init__(self, train, *, theta0=(0, 0, 0), omega0=(0, 0, 0), quasi_static_tau=None):
        super().__init__(train, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        tr = train
        self.beta = 1.0 - tr.alphas
        self.M = tr.mass_matrix
        self.h = None
        self.n = 0
        self.theta_in = self.theta_in_initial
        self.delta_now = self.delta_initial.copy()
        self.omega_now = self.omega_initial.copy()
        self.rates = [self.G.T @ self.omega_now]   # history of δ' at t_0..t_n
        self.frac = np.zeros(2)                      # D^α δ at t_n
        self._set_outputs(self.theta_in, self.omega_now, self.delta_now, tr.stiffnesses * self.delta_now)

    def _forces(self, delta, frac):
        return self.train.stiffnesses * delta + self.train.c_alphas * frac

    def _weights(self, n):
        """Product-trapezoid weights a_{j,n}, j = 0..n, for I^β at t_n (per mesh), times h^β/Γ(β+2)."""
        out = np.empty((2, n + 1))
        j = np.arange(n + 1, dtype=float)
        for i, b in enumerate(self.beta):
            k = n - j
            w = (k + 1) ** (b + 1) - 2 * k ** (b + 1) + np.abs(k - 1) ** (b + 1)
            w[0] = (n - 1) ** (b + 1) - (n - 1 - b) * n ** b
            w[n] = 1.0
            out[i] = w * self.h ** b / scipy.special.gamma(b + 2)
        return out

    def _advance(self, h, tau):
        if self.h is None:
            self.h = h
        elif not math.isclose(h, self.h, rel_tol=1e-12):
            raise ValueError(f"step size h = {h!r}: the reference solver needs a constant step ({self.h!r})")
        h = self.h
        G, M = self.G, self.M
        c, ca = self.train.stiffnesses, self.train.c_alphas
        # acceleration just after t_n: the held torque of this step against the forces at t_n
        acc = np.linalg.solve(M, tau - G @ self._forces(self.delta_now, self.frac))
        n = self.n + 1
        w = self._weights(n)
        hist = np.array(self.rates)  # (n, 2): δ' at t_0..t_{n-1}
        known = np.einsum("ij,ji->i", w[:, :n], hist)
        # predictors (everything but the new acceleration a)
        th_in_p = self.theta_in + h * self.omega_now[0] + h * h / 4 * acc[0]
        delta_p = self.delta_now + G.T @ (h * self.omega_now + h * h / 4 * acc)
        omega_p = self.omega_now + h / 2 * acc
        wn = w[:, n]
        # F = c(δ_p + h²/4 Gᵀa) + cα(known + wn (Gᵀω_p + h/2 Gᵀa))
        F_p = c * delta_p + ca * (known + wn * (G.T @ omega_p))
        S = M + G @ np.diag(c * h * h / 4 + ca * wn * h / 2) @ G.T
        a = np.linalg.solve(S, tau - G @ F_p)
        self.theta_in = th_in_p + h * h / 4 * a[0]
        self.delta_now = delta_p + h * h / 4 * (G.T @ a)
        self.omega_now = omega_p + h / 2 * a
        rate = G.T @ self.omega_now
        self.frac = known + wn * rate
        self.rates.append(rate)
        self.n = n
        self._set_outputs(self.theta_in, self.omega_now, self.delta_now, self._forces(self.delta_now, self.frac))

    def _memory(self):
        return {"h": self.h, "n": self.n, "theta_in": self.theta_in, "delta_now": self.delta_now,
                "omega_now": self.omega_now, "rates": np.array(self.rates), "frac": self.frac}

    def _restore(self, m):
        self.h, self.n, self.theta_in = m["h"], int(m["n"]), float(m["theta_in"])
        self.delta_now = np.array(m["delta_now"], dtype=float)
        self.omega_now = np.array(m["omega_now"], dtype=float)
        self.rates = list(np.array(m["rates"], dtype=float))
        self.frac = np.array(m["frac"], dtype=float)

