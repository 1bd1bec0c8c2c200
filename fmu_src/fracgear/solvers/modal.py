"""The modal solver: the paper's fractional modal series, exact for step-held torques."""
from __future__ import annotations

import numpy as np

from . import series
from .base import Stepper


class ModalStepper(Stepper):
    """The paper's fractional modal solution, exact for step-held torques.

    With proportional coupling the mass-normalised modes φ_s decouple the train:
    ξ_s'' + a_s D^α ξ_s + b_s ξ_s = φ_sᵀτ, a_s = κ ω_s², b_s = ω_s². From ξ_s(0), ξ̇_s(0) (Caputo,
    element relaxed) and load jumps Δf_k at t_k:
        ξ = ξ0 (1 − b S(t)) + ξ̇0 ζ(t) + Σ_k Δf_k S(t − t_k),  S = ∫ζ (unit-step response),
        ξ̇ = −b ξ0 ζ + ξ̇0 η + Σ_k Δf_k ζ(t − t_k),
        ξ̈ = −b ξ0 η + ξ̇0 η' + Σ_k Δf_k η(t − t_k),
    and the modal mesh load Q_s = f_s − ξ̈_s gives the tooth forces F = G⁺ M Φ Q.
    The rigid mode (b = 0) is integrated in closed form.
    """

    solver = "modal"

    def __init__(self, train, *, theta0=(0, 0, 0), omega0=(0, 0, 0), quasi_static_tau=None):
        if not train.is_proportional:
            raise ValueError("solver = 'modal' needs proportional coupling (alpha_1 == alpha_2 and "
                             "c_alpha_1/c_1 == c_alpha_2/c_2); use solver = 'memory' for this parameter set")
        super().__init__(train, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self.Phi = train.mode_shapes
        M = train.mass_matrix
        self.b = train.modal_omega2
        self.a = train.modal_omega_alpha2
        # within 1e-13 of 1 the branch-cut quadrature of `series` meets its pole: use α = 1 there
        # (the responses change by ~3(1 − α) relative)
        self.alpha = 1.0 if train.alpha_1 > 1.0 - 1e-13 else train.alpha_1
        theta0 = np.array(self._angles(self.theta_in_initial, self.delta_initial))
        self.xi0 = self.Phi.T @ M @ theta0
        self.xidot0 = self.Phi.T @ M @ self.omega_initial
        self.force_map = np.linalg.pinv(self.G) @ M @ self.Phi  # F = force_map @ Q
        self.delta_map = self.G.T @ self.Phi[:, 1:]             # δ from the elastic modes only
        self.jump_times = np.zeros(0)
        self.jumps = np.zeros((0, 3))   # modal load jumps Δf_k
        self.load = np.zeros(3)         # current modal load
        self._set_outputs(self.theta_in_initial, self.omega_initial, self.delta_initial,
                          train.stiffnesses * self.delta_initial)

    def _advance(self, h, tau):
        f = self.Phi.T @ tau
        if not np.array_equal(f, self.load):
            self.jump_times = np.append(self.jump_times, self.time)
            self.jumps = np.vstack([self.jumps, f - self.load])
            self.load = f
        self._evaluate(self.time + h)

    def _evaluate(self, t):
        lags = t - self.jump_times
        xi, xid, xidd = np.empty(3), np.empty(3), np.empty(3)
        # rigid mode: ξ'' = f
        df = self.jumps[:, 0]
        xi[0] = self.xi0[0] + self.xidot0[0] * t + df @ (lags ** 2) / 2
        xid[0] = self.xidot0[0] + df @ lags
        xidd[0] = self.load[0]
        times = np.concatenate(([t], lags))
        for s in (1, 2):
            S, z, e, er = series.modal_responses(times, self.alpha, self.a[s], self.b[s])
            x0, v0, b, df = self.xi0[s], self.xidot0[s], self.b[s], self.jumps[:, s]
            xi[s] = x0 * (1 - b * S[0]) + v0 * z[0] + df @ S[1:]
            xid[s] = -b * x0 * z[0] + v0 * e[0] + df @ z[1:]
            xidd[s] = -b * x0 * e[0] + v0 * er[0] + df @ e[1:]
        Q = self.load - xidd
        Q[0] = 0.0
        theta_in = self.Phi[0] @ xi
        delta = self.delta_map @ xi[1:]
        self._set_outputs(theta_in, self.Phi @ xid, delta, self.force_map @ Q)

    def _memory(self):
        return {"jump_times": self.jump_times, "jumps": self.jumps, "load": self.load}

    def _restore(self, m):
        self.jump_times = np.array(m["jump_times"], dtype=float)
        self.jumps = np.array(m["jumps"], dtype=float).reshape(-1, 3)
        self.load = np.array(m["load"], dtype=float)
