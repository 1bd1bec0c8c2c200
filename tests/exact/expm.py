"""Method C: closed forms for alpha_i in {0, 1} by the matrix exponential.

With integer orders the train (and the single mode) is an ordinary LTI system, so the matrix
exponential of its first-order form is exact over every held-torque segment: a third evaluation
that shares no transform or quadrature with the other two.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .common import integer_alpha, rigid_acceleration

__all__ = ["train_expm", "single_mode_expm"]


def _march_expm(aug, x0, t, steps, zero):
    """States at times t of x' = aug(u) x, with the input u piecewise constant: u jumps by d at
    each (t_k, d) of `steps` (starting from `zero`). Exact per held segment; inside a segment it
    marches from output to output (small |A dt|, accurate expm), caching per distinct dt."""
    bounds, levels, level = [0.0], [], zero
    for tk, d in steps:
        if tk > bounds[-1]:
            levels.append(level)
            bounds.append(tk)
        level = level + d
    levels.append(level)
    states = [x0]
    for j in range(1, len(bounds)):
        states.append(scipy.linalg.expm(aug(levels[j - 1]) * (bounds[j] - bounds[j - 1])) @ states[-1])
    X = np.empty((t.size, x0.size))
    last, cache = {}, {}
    for n in np.argsort(t, kind="stable"):
        tn = t[n]
        j = int(np.searchsorted(bounds, tn, side="right")) - 1
        t_prev, x_prev = last.get(j, (bounds[j], states[j]))
        dt = tn - t_prev
        if dt == 0:
            X[n] = x_prev
        else:
            if (j, dt) not in cache:     # a uniform grid has only a few distinct float steps
                cache[j, dt] = scipy.linalg.expm(aug(levels[j]) * dt)
            X[n] = cache[j, dt] @ x_prev
        last[j] = (tn, X[n])
    return X


def train_expm(S, t, steps, th0, om0):
    """alpha_i in {0, 1}: d'' + Q (Ks d + Kv d' - Ca0 d(0)) = G^T M^-1 tau is LTI; matrix
    exponential of its first-order form per held-torque segment.  The rigid mode is
    integrated in closed form (working in theta directly would lose digits of delta
    to the cancellation r1 th_in - r2 th_mid once the train has turned)."""
    if not integer_alpha(S):
        raise ValueError("method 'expm' needs every alpha_i in {0, 1}")
    spring = S.c + np.where(S.al == 0, S.ca, 0.0)
    visc = np.where(S.al == 1, S.ca, 0.0)
    ca0 = np.where(S.al == 0, S.ca, 0.0)          # alpha = 0: F = (c+ca) d - ca d(0)
    G, Q = S.G, S.Q
    d0, v0 = G.T @ th0, G.T @ om0
    w = S.whi  # state (d, d'/w): balanced matrix, fewer squarings
    A = np.zeros((5, 5))
    A[0:2, 2:4] = w * np.eye(2)
    A[2:4, 0:2] = -(Q * spring[None, :]) / w
    A[2:4, 2:4] = -(Q * visc[None, :])

    def aug(tau):
        Ab = A.copy()
        Ab[2:4, 4] = (Q @ (ca0 * d0) + G.T @ (S.Minv * tau)) / w
        return Ab

    X = _march_expm(aug, np.concatenate([d0, v0 / w, [1.0]]), t, steps, np.zeros(3))
    delta, ddot = X[:, 0:2], X[:, 2:4] * w
    # rigid mode
    xi = float(S.phi0 @ (S.Jd * th0)) / S.m0 + float(S.phi0 @ (S.Jd * om0)) / S.m0 * t
    xid = np.full(t.shape, float(S.phi0 @ (S.Jd * om0)) / S.m0)
    for tk, dtau in steps:
        acc = rigid_acceleration(S, dtau)
        sp = np.maximum(t - tk, 0.0)
        xi = xi + 0.5 * acc * sp * sp
        xid = xid + acc * sp
    T = (S.Minv[:, None] * G) @ np.linalg.inv(Q)     # theta = phi0 xi + M^-1 G Q^-1 delta
    theta = np.outer(xi, S.phi0) + delta @ T.T
    omega = np.outer(xid, S.phi0) + ddot @ T.T
    force = delta * spring - ca0 * d0 + ddot * visc
    return dict(theta=theta, omega=omega, delta=delta, force=force)




def single_mode_expm(t, alpha, a, b, xi0, xidot0, steps):
    """alpha in {0, 1}: the scalar oscillator as a 2x2 LTI system, marched like the train."""
    # alpha = 1: xi'' + a xi' + b xi = f;  alpha = 0: xi'' + (a + b) xi = f + a xi0
    w = math.sqrt(b + (a if alpha == 0 else 0.0))
    A = np.array([[0.0, w, 0.0],
                  [-(b + (a if alpha == 0 else 0.0)) / w, -(a if alpha == 1 else 0.0), 0.0],
                  [0.0, 0.0, 0.0]])
    off = a * xi0 if alpha == 0 else 0.0

    def aug(fv):
        Ab = A.copy()
        Ab[1, 2] = (fv + off) / w
        return Ab

    X = _march_expm(aug, np.array([xi0, xidot0 / w, 1.0]), t, steps, 0.0)
    return dict(xi=X[:, 0], xidot=X[:, 1] * w)


