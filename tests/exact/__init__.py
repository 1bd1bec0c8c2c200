"""Exact reference solutions for the two-stage gear train with fractional Kelvin-Voigt tooth
coupling, and for a single fractional modal oscillator -- for the tests only.

The package is deliberately independent of the package under test: it does not import
``fracgear`` and takes plain numbers in SI units (kg m^2, m, N/m, N s^alpha/m, s, N m, rad).
The model and its transform are stated in ``common``.  Three independent evaluations of the
train (``train_response(method=...)``), one module each:

* ``'talbot'`` (A, ``talbot``): fixed-Talbot inversion of the full 3x3 transform in mpmath, every
  value on two contours.
* ``'cut'`` (B, ``cut``): double precision; rigid mode in closed form, elastic kernels by residues
  at the principal-sheet poles plus the branch-cut integral, checked with two cut quadratures.
* ``'expm'`` (C, ``expm``): for alpha_i in {0, 1} the matrix exponential of the LTI system.

``single_mode`` solves the scalar fractional oscillator xi'' + a D^alpha xi + b xi = f with
separately written code (residues + cut, or mpmath's own ``invertlaplace`` Talbot routine as
cross-check).
"""
from __future__ import annotations

import numpy as np

from .common import check_times, compare, integer_alpha, setup_train, switching_steps
from .cut import principal_poles, single_mode_cut, single_mode_poles, train_cut
from .expm import single_mode_expm, train_expm
from .talbot import single_mode_talbot, train_talbot

__all__ = ["TABLE1", "train_response", "train_poles", "single_mode", "single_mode_poles"]

#: Table 1 of the seed paper (base radii at 20 deg, SI units).
TABLE1 = dict(
    J=(0.001837, 0.003837, 0.000071, 0.01740),
    r=(33.66683737e-3, 47.52965276e-3, 19.79579967e-3, 76.05754611e-3),
    c=3.45e9,
    c_alpha=2.5e6,
    alpha=0.5,
)


def train_response(J, r, c, c_alpha, alpha, t, torque_steps, theta0=(0, 0, 0),
                   omega0=(0, 0, 0), dps=25, method="auto", check=True, tol=None):
    """Exact response of the 3-DOF train to piecewise-constant torques.

    J: 4 inertias (J1, J2, J3, J4; J2+J3 share the middle shaft) or diag(M);
    r: base radii r1..r4 (m); c, c_alpha, alpha: scalars or one per mesh.
    t: 1-D array of times >= 0 (any order).  torque_steps: list of
    (t_k, (tau_in, tau_mid, tau_out)): the torque jumps to that vector at t_k
    and is held (zero before the first t_k).  theta0, omega0: initial state
    (the elements are relaxed: D^alpha delta(0) = 0).

    method: 'talbot' (A, mpmath, ``dps`` = decimal digits kept beyond the
    contour's cancellation), 'cut' (B, residues + branch cut, double),
    'expm' (C, alpha_i in {0, 1} only), 'auto' = 'expm' when possible else 'cut'.
    check: A evaluates everything on two contours and B with two cut
    quadratures, and raises RuntimeError when they differ by more than tol
    (relative to the max |value| of each quantity; default 1e-13 for A,
    1e-12 for B).

    Returns dict theta (N,3) rad, omega (N,3) rad/s, delta (N,2) m,
    force (N,2) N (tooth forces F_i), rows in the order of t.
    """
    S = setup_train(J, r, c, c_alpha, alpha)
    t = check_times(t)
    steps = switching_steps(torque_steps, 3)
    th0 = np.asarray(theta0, float).reshape(3)
    om0 = np.asarray(omega0, float).reshape(3)
    if method == "auto":
        method = "expm" if integer_alpha(S) else "cut"
    if method == "expm":
        return train_expm(S, t, steps, th0, om0)
    if method == "cut":
        res = train_cut(S, t, steps, th0, om0, refine=False)
        if check:
            res2 = train_cut(S, t, steps, th0, om0, refine=True)
            compare(res, res2, 1e-12 if tol is None else tol, "method B (two cut quadratures)")
        return res
    if method == "talbot":
        res = train_talbot(S, t, steps, th0, om0, setting=0, dps=dps)
        if check:
            res2 = train_talbot(S, t, steps, th0, om0, setting=1, dps=dps)
            compare(res, res2, 1e-13 if tol is None else tol, "method A (two Talbot contours)")
            return res2
        return res
    raise ValueError(f"unknown method {method!r}")


def train_poles(J, r, c, c_alpha, alpha):
    """Poles of det(M p^2 + sum D_i(p) g_i g_i^T) except the rigid p = 0:
    principal sheet, all of them (conjugate pairs), as used by method B."""
    return principal_poles(setup_train(J, r, c, c_alpha, alpha))


def single_mode(t, alpha, a, b, xi0=0.0, xidot0=0.0, f_steps=(), method="cut", check=True, tol=None):
    """Exact solution of xi'' + a D^alpha xi + b xi = f(t) (Caputo, relaxed at t = 0).

    b > 0, a >= 0, 0 <= alpha <= 1; f_steps: list of (t_k, f_k), f jumps to f_k
    at t_k and is held.  method: 'cut' = residues of the two principal-sheet
    poles of p^2 + a p^alpha + b plus the branch-cut integral (double precision;
    alpha in {0, 1}: 2x2 matrix exponential); 'talbot' = mpmath.invertlaplace
    (method='talbot') of the transforms themselves, degree tied to the pole
    modulus, each value at two degrees (check) and accepted if they agree.
    Returns dict xi (N,), xidot (N,).
    Kernels: with xi0 = 0, xidot0 = 1, f = 0 one gets xi = zeta = L^-1[1/P],
    xidot = eta = L^-1[p/P] of model.md.
    """
    t = check_times(t)
    if not (b > 0 and a >= 0 and 0 <= alpha <= 1):
        raise ValueError("need b > 0, a >= 0, 0 <= alpha <= 1")
    if a == 0:
        alpha = 0.0
    steps = [(tk, float(d[0])) for tk, d in switching_steps([(tk, [fk]) for tk, fk in f_steps], 1)]
    if method == "talbot":
        res = single_mode_talbot(t, alpha, a, b, xi0, xidot0, steps, 0)
        if check:
            res2 = single_mode_talbot(t, alpha, a, b, xi0, xidot0, steps, 1)
            compare(res, res2, 1e-13 if tol is None else tol, "single_mode talbot (two degrees)")
            return res2
        return res
    if method != "cut":
        raise ValueError(f"unknown method {method!r}")
    if alpha in (0.0, 1.0):
        return single_mode_expm(t, alpha, a, b, xi0, xidot0, steps)
    res = single_mode_cut(t, alpha, a, b, xi0, xidot0, steps, 1.0)
    if check:
        res2 = single_mode_cut(t, alpha, a, b, xi0, xidot0, steps, 0.7)
        compare(res, res2, 1e-12 if tol is None else tol, "single_mode cut (two quadratures)")
    return res


