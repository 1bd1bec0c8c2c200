"""Shared setup of the exact references: the train's matrices, the torque switching list, the
time grid, the rigid-mode acceleration and the comparison of two evaluations.

Model (shared/design/model.md), plain numbers in SI units (kg m^2, m, N/m, N s^alpha/m, s, N m,
rad)::

    M th'' + sum_i g_i F_i = tau(t),     d = G^T th,
    F_i = c_i d_i + ca_i D^{alpha_i} d_i            (Caputo, relaxed at t = 0)
    M = diag(J1, J2+J3, J4),  g1 = (r1, -r2, 0),  g2 = (0, r3, -r4).

alpha = 0 means F = c d + ca (d - d(0)); alpha = 1 a spring plus dashpot ca.
Laplace transform, with L[D^a x] = p^a X - p^(a-1) x(0) for 0 <= a <= 1::

    (M p^2 + sum_i D_i(p) g_i g_i^T) Th = M (p th0 + om0)
                                    + sum_i ca_i p^(alpha_i-1) g_i g_i^T th0 + tau^(p)
    D_i(p) = c_i + ca_i p^alpha_i,   F^_i = D_i(p) d^_i - ca_i p^(alpha_i-1) d_i(0).

Torques are piecewise constant (a list of switching times), so every response is a free response
plus shifted step responses; no transform with delays is ever inverted.
"""
from __future__ import annotations

import math
from fractions import Fraction
from types import SimpleNamespace

import numpy as np

__all__ = ["setup_train", "switching_steps", "check_times", "rigid_acceleration", "integer_alpha",
           "compare", "single_mode_bound"]


def setup_train(J, r, c, c_alpha, alpha):
    """Validate the plain-number parameters and build the matrices every method uses."""
    J = np.asarray(J, float).ravel()
    if J.size == 4:
        Jd = np.array([J[0], J[1] + J[2], J[3]])
    elif J.size == 3:
        Jd = J.copy()
    else:
        raise ValueError("J must have 4 entries (J1..J4) or 3 (diag of M)")
    r = np.asarray(r, float).ravel()
    if r.size != 4:
        raise ValueError("r must have 4 entries (base radii r1..r4, metres)")
    c = np.broadcast_to(np.asarray(c, float), (2,)).copy()
    ca = np.broadcast_to(np.asarray(c_alpha, float), (2,)).copy()
    al = np.broadcast_to(np.asarray(alpha, float), (2,)).copy()
    if np.any(Jd <= 0) or np.any(r <= 0):
        raise ValueError("inertias and radii must be positive")
    if np.any(al < 0) or np.any(al > 1):
        raise ValueError("alpha must be in [0, 1]")
    if np.any(ca < 0) or np.any(c < 0):
        raise ValueError("c and c_alpha must be >= 0")
    al[ca == 0] = 0.0  # no memory term: the order is irrelevant
    d0 = c + np.where(al == 0, ca, 0.0)  # D_i(0)
    if np.any(d0 <= 0):
        raise ValueError("each mesh needs a static stiffness (c_i > 0, or alpha_i = 0 with c_alpha_i > 0)")
    G = np.array([[r[0], 0.0], [-r[1], r[2]], [0.0, -r[3]]])
    Minv = 1.0 / Jd
    Q = G.T @ (Minv[:, None] * G)
    phi0 = np.array([1.0, r[0] / r[1], r[0] * r[2] / (r[1] * r[3])])
    m0 = float(phi0 @ (Jd * phi0))
    # bound on the modulus of every pole: |p|^2 <= ||Q|| max_i |D_i(p)|
    qn = np.linalg.norm(Q, 2)
    R = math.sqrt(qn * float(np.max(d0)))
    for _ in range(200):
        Rn = math.sqrt(qn * float(np.max(c + ca * R ** al)))
        if abs(Rn - R) <= 1e-14 * Rn:
            break
        R = Rn
    # for method A: same bound without the viscous (alpha = 1) elements, which do not
    # raise |Im p| (for them m p^2 + C p + K = 0 gives |Im p|^2 <= K/m)
    RA = math.sqrt(qn * float(np.max(d0)))
    for _ in range(200):
        RAn = math.sqrt(qn * float(np.max(c + np.where(al < 1, ca, 0.0) * RA ** al)))
        if abs(RAn - RA) <= 1e-14 * RAn:
            break
        RA = RAn
    lam = np.linalg.eigvals(Q * d0[None, :]).real
    return SimpleNamespace(Jd=Jd, r=r, c=c, ca=ca, al=al, d0=d0, G=G, Minv=Minv, Q=Q,
                           phi0=phi0, m0=m0, Rbound=1.05 * Rn, RA=1.05 * RAn, wlo=math.sqrt(lam.min()),
                           whi=math.sqrt(lam.max()))


def switching_steps(steps, n):
    """(t_k, value) switching list -> sorted list of (t_k, jump) with value 0 before the first."""
    out, prev = [], np.zeros(n)
    for tk, val in sorted(((float(tk), np.asarray(v, float).reshape(n)) for tk, v in steps),
                          key=lambda s: s[0]):
        if tk < 0 or not np.isfinite(tk):
            raise ValueError("switching times must be finite and >= 0")
        out.append((tk, val - prev))
        prev = val
    return out


def check_times(t):
    """The output times as a checked 1-D float array (s)."""
    t = np.atleast_1d(np.asarray(t, float))
    if t.ndim != 1 or np.any(t < 0) or not np.all(np.isfinite(t)):
        raise ValueError("t must be a 1-D array of finite times >= 0")
    return t


def rigid_acceleration(S, tau):
    """phi0^T tau / m0 with phi0^T tau in exact rational arithmetic (from the float radii and
    torques): for balanced torques the sum cancels, and a float dot product would leave a
    spurious rigid acceleration ~1e-16 |tau| / m0 whose angle grows like t^2."""
    r = [Fraction(float(x)) for x in S.r]
    phi = (Fraction(1), r[0] / r[1], r[0] * r[2] / (r[1] * r[3]))
    return float(sum(p * Fraction(float(x)) for p, x in zip(phi, tau))) / S.m0


def integer_alpha(S):
    """True when every alpha_i is 0 or 1 (the train is an ordinary LTI system)."""
    return bool(np.all((S.al == 0) | (S.al == 1)))



def compare(a, b, tol, what):
    """Raise RuntimeError when two evaluations (dicts of arrays) differ by more than tol,
    relative to the largest |value| of each quantity."""
    for k in a:
        scale = max(np.max(np.abs(a[k])), np.max(np.abs(b[k])), 1e-300)
        err = np.max(np.abs(a[k] - b[k])) / scale
        if not err <= tol:
            raise RuntimeError(f"{what}: {k} disagrees by {err:.3e} (relative to max |{k}|) > {tol:.1e}")




def single_mode_bound(alpha, a, b):
    """Bound (rad/s, 5 % margin) on the modulus of the poles of p^2 + a p^alpha + b."""
    R = math.sqrt(b)
    for _ in range(500):
        Rn = math.sqrt(b + a * R ** alpha)
        if abs(Rn - R) <= 1e-15 * Rn:
            break
        R = Rn
    return 1.05 * Rn


