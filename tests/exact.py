"""Exact reference solutions for the two-stage gear train with fractional
Kelvin-Voigt tooth coupling -- for the tests only.

This module is deliberately independent of the package under test: it does not
import ``fracgear`` and takes plain numbers in SI units (kg m^2, m, N/m,
N s^alpha/m, s, N m, rad).

Model (shared/design/model.md)::

    M th'' + sum_i g_i F_i = tau(t),     d = G^T th,
    F_i = c_i d_i + ca_i D^{alpha_i} d_i            (Caputo, relaxed at t = 0)
    M = diag(J1, J2+J3, J4),  g1 = (r1, -r2, 0),  g2 = (0, r3, -r4).

alpha = 0 means F = c d + ca (d - d(0)); alpha = 1 a spring plus dashpot ca.
Laplace transform, with L[D^a x] = p^a X - p^(a-1) x(0) for 0 <= a <= 1::

    (M p^2 + sum_i D_i(p) g_i g_i^T) Th = M (p th0 + om0)
                                    + sum_i ca_i p^(alpha_i-1) g_i g_i^T th0 + tau^(p)
    D_i(p) = c_i + ca_i p^alpha_i,   F^_i = D_i(p) d^_i - ca_i p^(alpha_i-1) d_i(0).

Torques are piecewise constant (a list of switching times), so every response
is a free response plus shifted step responses; no transform with delays is
ever inverted.

Three independent evaluations of the train (``train_response(method=...)``):

* ``'talbot'`` (A): fixed-Talbot inversion of the full 3x3 transform above in
  mpmath at high precision (no modal or rigid-body split).  The degree is tied
  to an a-priori bound on |Im p| of the poles times the time (the mpmath
  default silently drops the lightly damped modes at large omega*t); every
  value is computed on two different contours (degree, precision, time
  windows) and accepted only if both agree.
* ``'cut'`` (B): double precision.  The rigid mode phi0 (null vector of every
  g_i^T) decouples exactly, xi0'' = phi0^T tau / (phi0^T M phi0).  The elastic
  part is written in the mesh deflections, d'' + Q F = G^T M^-1 tau with
  Q = G^T M^-1 G, i.e. B(p) = p^2 I + Q diag(D_i(p)), and its kernels are
  inverted as residues at the poles of det B on the principal sheet plus the
  integral along both sides of the cut on the negative real axis (explicit
  branches p^a = r^a e^{+-i pi a}), plus the 1/p term at p = 0.
* ``'expm'`` (C): for alpha_i in {0, 1} the train is an ordinary LTI system:
  matrix exponential of the first-order form (exact for held torques).

``single_mode`` solves the scalar fractional oscillator xi'' + a D^alpha xi +
b xi = f with separately written code (residues + cut, or mpmath's own
``invertlaplace`` Talbot routine as cross-check).
"""
from __future__ import annotations

import math
from fractions import Fraction
from types import SimpleNamespace

import mpmath as mp
import numpy as np
import scipy.linalg

__all__ = ["TABLE1", "train_response", "train_poles", "single_mode", "single_mode_poles"]

#: Table 1 of the seed paper (base radii at 20 deg, SI units).
TABLE1 = dict(
    J=(0.001837, 0.003837, 0.000071, 0.01740),
    r=(33.66683737e-3, 47.52965276e-3, 19.79579967e-3, 76.05754611e-3),
    c=3.45e9,
    c_alpha=2.5e6,
    alpha=0.5,
)

_OUT = ("theta", "omega", "delta", "force")
_NOUT = {"theta": 3, "omega": 3, "delta": 2, "force": 2}


# ----------------------------------------------------------------------------
# parameters and inputs
# ----------------------------------------------------------------------------
def _setup(J, r, c, c_alpha, alpha):
    """Validate the plain-number parameters and build the matrices used below."""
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


def _steps(steps, n):
    """(t_k, value) switching list -> sorted list of (t_k, jump) with value 0 before the first."""
    out, prev = [], np.zeros(n)
    for tk, val in sorted(((float(tk), np.asarray(v, float).reshape(n)) for tk, v in steps),
                          key=lambda s: s[0]):
        if tk < 0 or not np.isfinite(tk):
            raise ValueError("switching times must be finite and >= 0")
        out.append((tk, val - prev))
        prev = val
    return out


def _times(t):
    t = np.atleast_1d(np.asarray(t, float))
    if t.ndim != 1 or np.any(t < 0) or not np.all(np.isfinite(t)):
        raise ValueError("t must be a 1-D array of finite times >= 0")
    return t


def _rigid_acceleration(S, tau):
    """phi0^T tau / m0 with phi0^T tau in exact rational arithmetic (from the float radii and
    torques): for balanced torques the sum cancels, and a float dot product would leave a
    spurious rigid acceleration ~1e-16 |tau| / m0 whose angle grows like t^2."""
    r = [Fraction(float(x)) for x in S.r]
    phi = (Fraction(1), r[0] / r[1], r[0] * r[2] / (r[1] * r[3]))
    return float(sum(p * Fraction(float(x)) for p, x in zip(phi, tau))) / S.m0


def _integer_alpha(S):
    return bool(np.all((S.al == 0) | (S.al == 1)))


# ----------------------------------------------------------------------------
# public API: the train
# ----------------------------------------------------------------------------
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
    S = _setup(J, r, c, c_alpha, alpha)
    t = _times(t)
    steps = _steps(torque_steps, 3)
    th0 = np.asarray(theta0, float).reshape(3)
    om0 = np.asarray(omega0, float).reshape(3)
    if method == "auto":
        method = "expm" if _integer_alpha(S) else "cut"
    if method == "expm":
        return _train_expm(S, t, steps, th0, om0)
    if method == "cut":
        res = _train_cut(S, t, steps, th0, om0, refine=False)
        if check:
            res2 = _train_cut(S, t, steps, th0, om0, refine=True)
            _compare(res, res2, 1e-12 if tol is None else tol, "method B (two cut quadratures)")
        return res
    if method == "talbot":
        res = _train_talbot(S, t, steps, th0, om0, setting=0, dps=dps)
        if check:
            res2 = _train_talbot(S, t, steps, th0, om0, setting=1, dps=dps)
            _compare(res, res2, 1e-13 if tol is None else tol, "method A (two Talbot contours)")
            return res2
        return res
    raise ValueError(f"unknown method {method!r}")


def train_poles(J, r, c, c_alpha, alpha):
    """Poles of det(M p^2 + sum D_i(p) g_i g_i^T) except the rigid p = 0:
    principal sheet, all of them (conjugate pairs), as used by method B."""
    return _poles(_setup(J, r, c, c_alpha, alpha))


def _compare(a, b, tol, what):
    for k in a:
        scale = max(np.max(np.abs(a[k])), np.max(np.abs(b[k])), 1e-300)
        err = np.max(np.abs(a[k] - b[k])) / scale
        if not err <= tol:
            raise RuntimeError(f"{what}: {k} disagrees by {err:.3e} (relative to max |{k}|) > {tol:.1e}")


# ----------------------------------------------------------------------------
# method C: matrix exponential (alpha_i in {0, 1})
# ----------------------------------------------------------------------------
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


def _train_expm(S, t, steps, th0, om0):
    """alpha_i in {0, 1}: d'' + Q (Ks d + Kv d' - Ca0 d(0)) = G^T M^-1 tau is LTI; matrix
    exponential of its first-order form per held-torque segment.  The rigid mode is
    integrated in closed form (working in theta directly would lose digits of delta
    to the cancellation r1 th_in - r2 th_mid once the train has turned)."""
    if not _integer_alpha(S):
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
        acc = _rigid_acceleration(S, dtau)
        sp = np.maximum(t - tk, 0.0)
        xi = xi + 0.5 * acc * sp * sp
        xid = xid + acc * sp
    T = (S.Minv[:, None] * G) @ np.linalg.inv(Q)     # theta = phi0 xi + M^-1 G Q^-1 delta
    theta = np.outer(xi, S.phi0) + delta @ T.T
    omega = np.outer(xid, S.phi0) + ddot @ T.T
    force = delta * spring - ca0 * d0 + ddot * visc
    return dict(theta=theta, omega=omega, delta=delta, force=force)


# ----------------------------------------------------------------------------
# method B: rigid mode + elastic kernels by residues and branch cut
# ----------------------------------------------------------------------------
def _pw(p, a):
    """Principal p**a with the exact integer cases."""
    if a == 0:
        return np.ones_like(p)
    if a == 1:
        return p
    return p ** a


def _pw_cut(rr, a):
    """p**a on the upper side of the cut, p = rr e^{+i pi}, branch written explicitly."""
    if a == 0:
        return np.ones(np.shape(rr), complex)
    if a == 1:
        return -np.asarray(rr, float) + 0j
    return rr ** a * complex(math.cos(math.pi * a), math.sin(math.pi * a))


def _Bmat(S, p2, pa, s=1.0):
    """Entries of B = p^2 I + Q diag(D) and D, given p^2 and (p^a1, p^a2)."""
    s1 = 1.0 if S.al[0] == 0 else s      # continuation scales only the memory terms
    s2 = 1.0 if S.al[1] == 0 else s
    D1 = S.c[0] + s1 * S.ca[0] * pa[0]
    D2 = S.c[1] + s2 * S.ca[1] * pa[1]
    Q = S.Q
    return (p2 + Q[0, 0] * D1, Q[0, 1] * D2, Q[1, 0] * D1, p2 + Q[1, 1] * D2), (D1, D2)


def _det_ddet(S, p, s=1.0):
    """det B(p) and d/dp det B(p) on the principal sheet (damping scaled by s)."""
    pa = [_pw(p, a) for a in S.al]
    (b11, b12, b21, b22), _ = _Bmat(S, p * p, pa, s)
    dD = [s * S.ca[i] * S.al[i] * pa[i] / p if S.al[i] != 0 else 0 * p for i in range(2)]
    Q = S.Q
    d11, d12, d21, d22 = 2 * p + Q[0, 0] * dD[0], Q[0, 1] * dD[1], Q[1, 0] * dD[0], 2 * p + Q[1, 1] * dD[1]
    return b11 * b22 - b12 * b21, d11 * b22 + b11 * d22 - d12 * b21 - b12 * d21


def _newton(f, p, tol=4e-16, maxit=60):
    for _ in range(maxit):
        v, dv = f(p)
        dp = v / dv
        p = p - dp
        if abs(dp) <= tol * abs(p):
            return p, True
    return p, False


def _poles(S):
    """All poles of det B on the principal sheet (conjugates included)."""
    if _integer_alpha(S):
        P = np.polynomial.polynomial
        d0 = np.where(S.al == 0, S.c + S.ca, S.c)
        d1 = np.where(S.al == 1, S.ca, 0.0)
        Q = S.Q
        b11 = [Q[0, 0] * d0[0], Q[0, 0] * d1[0], 1.0]
        b22 = [Q[1, 1] * d0[1], Q[1, 1] * d1[1], 1.0]
        cross = P.polymul([d0[0], d1[0]], [d0[1], d1[1]]) * (Q[0, 1] * Q[1, 0])
        coef = P.polysub(P.polymul(b11, b22), cross)
        roots = P.polyroots(coef).astype(complex)
        roots = np.array([_newton(lambda z: _det_ddet(S, z), z)[0] for z in roots])
        # conjugate-exact set
        up = roots[roots.imag > 1e-12 * np.abs(roots)]
        real = roots[np.abs(roots.imag) <= 1e-12 * np.abs(roots)].real + 0j
        poles = np.concatenate([up, up.conj(), real])
    else:
        up = _track_roots(lambda z, s: _det_ddet(S, z, s),
                          1j * np.sqrt(np.linalg.eigvals(S.Q * S.d0[None, :]).real))
        n = _count_upper(lambda z: _det_ddet(S, z)[0],
                         lambda rr: _det_cut(S, rr), S.wlo, S.Rbound)
        if n != up.size:
            raise RuntimeError(f"argument principle finds {n} poles in the upper half, tracked {up.size}")
        poles = np.concatenate([up, up.conj()])
    if poles.size != 4:
        raise RuntimeError("expected 4 poles")
    dmin = min(abs(a - b) / max(abs(a), abs(b)) for i, a in enumerate(poles) for b in poles[i + 1:])
    if dmin < 1e-9:
        raise ValueError("(nearly) repeated pole: residue formula not applicable; use method='expm' or 'talbot'")
    return poles


def _det_cut(S, rr):
    pa = [_pw_cut(rr, a) for a in S.al]
    (b11, b12, b21, b22), _ = _Bmat(S, rr * rr + 0j, pa)
    return b11 * b22 - b12 * b21


def _track_roots(fs, start, nsteps=40):
    """Follow roots of fs(p, s) from s = 0 (start) to s = 1 by Newton continuation."""
    roots = []
    for p in np.atleast_1d(start):
        s, ds = 0.0, 1.0 / nsteps
        while s < 1.0:
            sn = min(1.0, s + ds)
            q, ok = _newton(lambda z: fs(z, sn), p)
            if ok and abs(q - p) < 0.25 * abs(p) and q.imag > 0 and abs(np.angle(q)) < math.pi:
                p, s = q, sn
                ds = min(2 * ds, 0.1)
            else:
                ds /= 2
                if ds < 1e-9:
                    raise RuntimeError("pole continuation failed")
        roots.append(p)
    roots = np.array(roots)
    for i in range(roots.size):
        for j in range(i):
            if abs(roots[i] - roots[j]) < 1e-8 * abs(roots[i]):
                raise RuntimeError("pole continuation merged two roots")
    return roots


def _count_upper(f, fcut, wlo, whi):
    """Zeros of f in 0 < arg p < pi (principal sheet) by the argument principle;
    fcut gives f on the upper side of the cut, p = r e^{i pi}."""
    eps, big = 1e-8 * wlo, 1e8 * whi
    rr = np.geomspace(eps, big, 40001)
    ph = np.linspace(0, math.pi, 20001)
    pieces = [f(rr + 0j),                                   # positive real axis, outwards
              f(big * np.exp(1j * ph[:-1])),                # large arc
              fcut(rr[::-1]),                               # upper side of the cut, inwards
              f(eps * np.exp(1j * ph[::-1][1:]))]           # small arc back to p = eps
    z = np.concatenate([pieces[0], pieces[1], pieces[2], pieces[3], pieces[0][:1]])
    tot = np.sum(np.diff(np.unwrap(np.angle(z)))) / (2 * math.pi)
    n = int(round(tot))
    if abs(tot - n) > 1e-3:
        raise RuntimeError(f"argument principle did not give an integer ({tot})")
    return n


def _elastic_kernels(S, s, poles, refine=False):
    """2x2 kernels at times s > 0 (array):
    K0 = L^-1[B^-1/p], K1 = L^-1[B^-1], K2 = L^-1[p B^-1],
    KF0 = L^-1[D B^-1/p], KF1 = L^-1[D B^-1].   Returns dict name -> (N,2,2)."""
    s = np.asarray(s, float)
    out = {k: np.zeros((s.size, 2, 2)) for k in ("K0", "K1", "K2", "KF0", "KF1")}
    if s.size == 0:
        return out
    # residues: adj B(p_k) / det'(p_k)
    pa = [_pw(poles, a) for a in S.al]
    (b11, b12, b21, b22), (D1, D2) = _Bmat(S, poles * poles, pa)
    _, dd = _det_ddet(S, poles)
    R = np.empty((poles.size, 2, 2), complex)
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = b22 / dd, -b12 / dd, -b21 / dd, b11 / dd
    Dm = np.zeros((poles.size, 2, 2), complex)
    Dm[:, 0, 0], Dm[:, 1, 1] = D1, D2
    E = np.exp(np.outer(s, poles))
    mult = {"K0": R / poles[:, None, None], "K1": R, "K2": R * poles[:, None, None],
            "KF0": Dm @ R / poles[:, None, None], "KF1": Dm @ R}
    for k, m in mult.items():
        out[k] += np.einsum("tk,kij->tij", E, m).real
    # the 1/p at p = 0
    B0 = S.Q * S.d0[None, :]
    B0i = np.linalg.inv(B0)
    out["K0"] += B0i
    out["KF0"] += np.diag(S.d0) @ B0i
    # branch cut: f(t) += int_0^inf -(1/pi) Im Y(r e^{i pi}) e^{-r t} dr, r = e^u
    frac = (S.al > 0) & (S.al < 1) & (S.ca > 0)
    if np.any(frac):
        amin = S.al[frac].min()
        up = poles[poles.imag > 0]
        dstrip = min(math.pi / 2, float(np.min(math.pi - np.angle(up)))) if up.size else math.pi / 2
        h = min(0.1, dstrip / 6.0)
        # the integrand ~ r^alpha_min near r = 0: start where (r/w)^alpha_min ~ e^-40
        # (r >= e^-650 keeps 1/r finite; for alpha_min < ~0.05 that truncation shows)
        umin = max(math.log(S.wlo) - 40.0 / amin, -600.0)
        umax = max(math.log(S.Rbound) + 10.0, math.log(46.0 / s.min()))
        if refine:
            h *= 0.7
            umin = max(umin - 10.0 / amin, -650.0)
            umax += 2.0
        u = np.arange(umin, umax + h, h)
        rr = np.exp(u)
        pac = [_pw_cut(rr, a) for a in S.al]
        (c11, c12, c21, c22), (E1, E2) = _Bmat(S, rr * rr + 0j, pac)
        det = c11 * c22 - c12 * c21
        inv = np.empty((rr.size, 2, 2), complex)
        inv[:, 0, 0], inv[:, 0, 1], inv[:, 1, 0], inv[:, 1, 1] = c22 / det, -c12 / det, -c21 / det, c11 / det
        Dc = np.zeros((rr.size, 2, 2), complex)
        Dc[:, 0, 0], Dc[:, 1, 1] = E1, E2
        pc = -rr[:, None, None]   # p on the cut, exactly real
        Y = {"K0": inv / pc, "K1": inv, "K2": inv * pc, "KF0": Dc @ inv / pc, "KF1": Dc @ inv}
        W = np.exp(-np.outer(s, rr)) * (h * rr)[None, :]
        for k, y in Y.items():
            out[k] += np.einsum("tj,jab->tab", W, -y.imag / math.pi)
    return out


def _kernel_lookup(S, svals, poles, refine):
    """Kernels at arbitrary shifts: zero for s < 0, initial values at s = 0."""
    svals = np.asarray(svals, float)
    pos = np.unique(svals[svals > 0])
    kern = _elastic_kernels(S, pos, poles, refine)
    res = {k: np.zeros((svals.size, 2, 2)) for k in kern}
    idx = np.searchsorted(pos, svals)
    m = svals > 0
    for k in kern:
        res[k][m] = kern[k][idx[m]]
    z = svals == 0
    res["K2"][z] = np.eye(2)
    res["KF1"][z] = np.diag(np.where(S.al == 1, S.ca, 0.0))
    return res


def _train_cut(S, t, steps, th0, om0, refine=False):
    poles = _poles(S)
    G, Q = S.G, S.Q
    C = np.diag(S.c)
    d0, v0 = G.T @ th0, G.T @ om0
    Kt = _kernel_lookup(S, t, poles, refine)
    QCd0 = Q @ C @ d0
    delta = d0 + Kt["K1"] @ v0 - Kt["K0"] @ QCd0
    ddot = Kt["K2"] @ v0 - Kt["K1"] @ QCd0
    force = S.c * d0 + Kt["KF1"] @ v0 - Kt["KF0"] @ QCd0
    xi = float(S.phi0 @ (S.Jd * th0)) / S.m0 + float(S.phi0 @ (S.Jd * om0)) / S.m0 * t
    xid = np.full(t.shape, float(S.phi0 @ (S.Jd * om0)) / S.m0)
    for tk, dtau in steps:
        sk = t - tk
        Ks = _kernel_lookup(S, sk, poles, refine)
        u = G.T @ (S.Minv * dtau)
        delta += Ks["K0"] @ u
        ddot += Ks["K1"] @ u
        force += Ks["KF0"] @ u
        acc = _rigid_acceleration(S, dtau)
        sp = np.maximum(sk, 0.0)
        xi += 0.5 * acc * sp * sp
        xid += acc * sp
    T = (S.Minv[:, None] * G) @ np.linalg.inv(Q)     # theta_elastic = M^-1 G Q^-1 delta
    theta = np.outer(xi, S.phi0) + delta @ T.T
    omega = np.outer(xid, S.phi0) + ddot @ T.T
    return dict(theta=theta, omega=omega, delta=delta, force=force)


# ----------------------------------------------------------------------------
# method A: fixed Talbot in mpmath, full 3x3 transform
# ----------------------------------------------------------------------------
_TALBOT_SETTINGS = (  # (kappa, M0, window ratio, extra digits)
    (2.0, 32, 16.0, 0),
    (2.6, 44, 10.0, 10),
)


class _MPTrain:
    """The 3x3 transform in mpmath: at one Laplace abscissa p, 10 outputs
    (theta^ 3, omega^ 3, delta^ 2, force^ 2) for each torque jump tau_k (tau^ = tau_k / p)
    and, last, for the free response from (th0, om0)."""

    def __init__(self, S, th0, om0, rhs):
        f = mp.mpf
        self.J = [f(x) for x in S.Jd]
        self.r = [f(x) for x in S.r]
        self.c = [f(x) for x in S.c]
        self.ca = [f(x) for x in S.ca]
        self.al = [float(a) for a in S.al]
        self.th0 = [f(x) for x in th0]
        self.om0 = [f(x) for x in om0]
        r = self.r
        self.d0 = [r[0] * self.th0[0] - r[1] * self.th0[1], r[2] * self.th0[1] - r[3] * self.th0[2]]
        self.free = any(x != 0 for x in list(th0) + list(om0))
        self.rhs = [[f(x) for x in v] for v in rhs]

    def _pa(self, p, a):
        if a == 0:
            return mp.mpf(1)
        if a == 1:
            return p
        if a == 0.5:
            return mp.sqrt(p)
        return mp.exp(mp.mpf(a) * mp.log(p))

    def __call__(self, p):
        J, r, c, ca = self.J, self.r, self.c, self.ca
        pa0 = self._pa(p, self.al[0])
        pa = [pa0, pa0 if self.al[1] == self.al[0] else self._pa(p, self.al[1])]
        D = [c[0] + ca[0] * pa[0], c[1] + ca[1] * pa[1]]
        p2 = p * p
        a00 = J[0] * p2 + D[0] * r[0] ** 2
        a01 = -D[0] * (r[0] * r[1])
        a11 = J[1] * p2 + D[0] * r[1] ** 2 + D[1] * r[2] ** 2
        a12 = -D[1] * (r[2] * r[3])
        a22 = J[2] * p2 + D[1] * r[3] ** 2
        # symmetric tridiagonal: adjugate / det
        c00, c01, c02 = a11 * a22 - a12 * a12, -a01 * a22, a01 * a12
        c11, c12, c22 = a00 * a22, -a00 * a12, a00 * a11 - a01 * a01
        idet = 1 / (a00 * c00 + a01 * c01)
        ip = 1 / p
        i00, i01, i02, i11, i12, i22 = (x * idet for x in (c00, c01, c02, c11, c12, c22))
        inv = ((i00, i01, i02), (i01, i11, i12), (i02, i12, i22))
        out = []
        for v in self.rhs:                          # torque jump v at t_k: tau^ = v / p
            om = [inv[i][0] * v[0] + inv[i][1] * v[1] + inv[i][2] * v[2] for i in range(3)]
            th = [om[0] * ip, om[1] * ip, om[2] * ip]
            de = [r[0] * th[0] - r[1] * th[1], r[2] * th[1] - r[3] * th[2]]
            out += th + om + de + [D[0] * de[0], D[1] * de[1]]
        if self.free:
            q = [ca[i] * (pa[i] * ip) * self.d0[i] for i in range(2)]   # ca p^(alpha-1) d(0)
            rhs = [J[0] * (p * self.th0[0] + self.om0[0]) + r[0] * q[0],
                   J[1] * (p * self.th0[1] + self.om0[1]) - r[1] * q[0] + r[2] * q[1],
                   J[2] * (p * self.th0[2] + self.om0[2]) - r[3] * q[1]]
            th = [inv[i][0] * rhs[0] + inv[i][1] * rhs[1] + inv[i][2] * rhs[2] for i in range(3)]
            de = [r[0] * th[0] - r[1] * th[1], r[2] * th[1] - r[3] * th[2]]
            out += th + [p * th[i] - self.th0[i] for i in range(3)] + de + \
                [D[i] * de[i] - q[i] for i in range(2)]
        return out


def _mag(z):
    """Exponent e with |Re z|, |Im z| < 2^e (cheap; zero -> very small)."""
    parts = z._mpc_ if isinstance(z, mp.mpc) else (z._mpf_,)
    return max([p[2] + p[3] for p in parts if p[1]] or [-10 ** 6])


def _fix(z, shift):
    """(Re z, Im z) * 2^shift truncated to Python ints."""
    out = []
    for part in ((z._mpc_) if isinstance(z, mp.mpc) else (z._mpf_, mp.libmp.fzero)):
        sign, man, exp, _ = part
        e = exp + shift
        v = man << e if e >= 0 else man >> -e
        out.append(-v if sign else v)
    return out[0], out[1]


def _fixed_talbot(F, jobs, Rb, setting, dps):
    """Fixed-Talbot inversion (Abate-Valko) of the vector function F(p).

    jobs: list of (times > 0, column slice of F's output); returns one
    (len(times), ncols) float array per job.  One contour per window
    (T/ratio, T] of all times, scaled with its largest time T; degree
    M = kappa*Rb*T + M0 so that every pole (|Im p| <= Rb) lies well inside the
    contour; working precision = 0.4 M log10(e) (the size of the cancellation)
    + dps digits.  The sums sum_k Re[w_k e^{t p_k} F(p_k)] are done in
    fixed-point integer arithmetic; e^{t p_k} is propagated from the previous
    time by the exact time difference (cached, so a uniform grid costs one
    product per node and time)."""
    kappa, M0, ratio, extra = _TALBOT_SETTINGS[setting]
    jobs = [(np.asarray(tj, float), sl) for tj, sl in jobs]
    out = [np.zeros((tj.size, sl.stop - sl.start)) for tj, sl in jobs]
    U = np.unique(np.concatenate([tj for tj, _ in jobs] + [np.zeros(0)]))[::-1]
    i = 0
    while i < U.size:
        T = U[i]
        j = i
        while j < U.size and U[j] > T / ratio:
            j += 1
        win = U[i:j][::-1]                      # ascending times of this window
        lo = U[j] if j < U.size else -1.0
        i = j
        M = int(math.ceil(kappa * Rb * T)) + M0
        wdps = int(math.ceil(0.4 * M / math.log(10))) + dps + extra + 5
        with mp.workdps(wdps):
            prec = mp.mp.prec
            rd = mp.mpf(2 * M) / (5 * mp.mpf(T))
            nodes, wts = [rd], [rd / (2 * M)]
            for k in range(1, M):
                th = mp.pi * k / M
                ct = mp.cot(th)
                nodes.append(rd * th * (ct + 1j))
                wts.append(mp.mpc(1, th + (th * ct - 1) * ct) * rd / M)
            xre = [mp.re(p) for p in nodes]
            X = [[v * wts[k] for v in F(p)] for k, p in enumerate(nodes)]
            step = rd * mp.pi / M                # Im p_k = rd pi k / M

            def erow(tm):                        # e^{t p_k}, k = 0..M-1
                zs, zk, e = mp.expj(tm * step), mp.mpf(1), []
                for k in range(M):
                    e.append(mp.exp(tm * xre[k]) * zk)
                    zk = zk * zs
                return e

            rows, prev, prev_t, cache = {}, None, None, {}
            for tv in win:
                tm = mp.mpf(tv)
                if prev is None:
                    e = erow(tm)
                else:
                    d = tm - prev_t                # exact at this precision
                    if d not in cache:
                        cache[d] = erow(d)
                    e = [x * y for x, y in zip(prev, cache[d])]
                prev, prev_t = e, tm
                sc = max(_mag(z) for z in e)
                ints = [_fix(z, prec - sc) for z in e]
                rows[tv] = (sc, [x[0] for x in ints], [x[1] for x in ints])
            for (tj, sl), res in zip(jobs, out):
                sel = np.nonzero((tj > lo) & (tj <= T))[0]
                if sel.size == 0:
                    continue
                cols = range(sl.start, sl.stop)
                xs = [max(_mag(X[k][c]) for k in range(M)) for c in cols]
                XR = np.empty((M, len(xs)), dtype=object)
                XI = np.empty((M, len(xs)), dtype=object)
                for k in range(M):
                    for n, c in enumerate(cols):
                        XR[k, n], XI[k, n] = _fix(X[k][c], prec - xs[n])
                ER = np.array([rows[tj[q]][1] for q in sel], dtype=object)
                EI = np.array([rows[tj[q]][2] for q in sel], dtype=object)
                acc = ER.dot(XR) - EI.dot(XI)
                for m, q in enumerate(sel):
                    sc = rows[tj[q]][0]
                    for n in range(len(xs)):
                        res[q, n] = float(mp.ldexp(mp.mpf(int(acc[m, n])), sc + xs[n] - 2 * prec))
    return out


def _train_talbot(S, t, steps, th0, om0, setting, dps):
    steps = [(tk, d) for tk, d in steps if np.any(d != 0)]
    Fm = _MPTrain(S, th0, om0, [d for _, d in steps])
    jobs = [((t - tk)[t > tk], slice(10 * k, 10 * k + 10)) for k, (tk, _) in enumerate(steps)]
    if Fm.free:
        jobs.append((t[t > 0], slice(10 * len(steps), 10 * len(steps) + 10)))
    vals = _fixed_talbot(Fm, jobs, S.RA, setting, dps)
    # initial state (t = 0 exactly), kept for t > 0 only if there is no free response
    d0 = S.G.T @ th0
    res = {"theta": np.tile(th0, (t.size, 1)), "omega": np.tile(om0, (t.size, 1)),
           "delta": np.tile(d0, (t.size, 1)), "force": np.tile(S.c * d0, (t.size, 1))}
    res["force"][t == 0] += np.where(S.al == 1, S.ca, 0.0) * (S.G.T @ om0)
    masks = [t > tk for tk, _ in steps] + ([t > 0] if Fm.free else [])
    order = ([len(steps)] if Fm.free else []) + list(range(len(steps)))   # free response first
    for n in order:
        o = 0
        for k in _OUT:
            part = vals[n][:, o:o + _NOUT[k]]
            if n == len(steps):
                res[k][masks[n]] = part
            else:
                res[k][masks[n]] += part
            o += _NOUT[k]
    return res


# ----------------------------------------------------------------------------
# the scalar fractional oscillator (written separately from the train code)
# ----------------------------------------------------------------------------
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
    t = _times(t)
    if not (b > 0 and a >= 0 and 0 <= alpha <= 1):
        raise ValueError("need b > 0, a >= 0, 0 <= alpha <= 1")
    if a == 0:
        alpha = 0.0
    steps = [(tk, float(d[0])) for tk, d in _steps([(tk, [fk]) for tk, fk in f_steps], 1)]
    if method == "talbot":
        res = _sm_talbot(t, alpha, a, b, xi0, xidot0, steps, 0)
        if check:
            res2 = _sm_talbot(t, alpha, a, b, xi0, xidot0, steps, 1)
            _compare(res, res2, 1e-13 if tol is None else tol, "single_mode talbot (two degrees)")
            return res2
        return res
    if method != "cut":
        raise ValueError(f"unknown method {method!r}")
    if alpha in (0.0, 1.0):
        return _sm_expm(t, alpha, a, b, xi0, xidot0, steps)
    res = _sm_cut(t, alpha, a, b, xi0, xidot0, steps, 1.0)
    if check:
        res2 = _sm_cut(t, alpha, a, b, xi0, xidot0, steps, 0.7)
        _compare(res, res2, 1e-12 if tol is None else tol, "single_mode cut (two quadratures)")
    return res


def single_mode_poles(alpha, a, b):
    """The two poles (conjugate pair) of p^2 + a p^alpha + b on the principal sheet, 0 < alpha < 1."""
    return _sm_poles(alpha, a, b)


def _sm_bound(alpha, a, b):
    R = math.sqrt(b)
    for _ in range(500):
        Rn = math.sqrt(b + a * R ** alpha)
        if abs(Rn - R) <= 1e-15 * Rn:
            break
        R = Rn
    return 1.05 * Rn


def _sm_poles(alpha, a, b):
    def fs(p, s):
        pa = p ** alpha
        return p * p + s * a * pa + b, 2 * p + s * a * alpha * pa / p

    # continuation in the damping from the undamped pole i sqrt(b)
    p, s, ds = 1j * math.sqrt(b), 0.0, 0.05
    while s < 1:
        sn = min(1.0, s + ds)
        q = p
        ok = False
        for _ in range(60):
            v, dv = fs(q, sn)
            dq = v / dv
            q -= dq
            if abs(dq) <= 4e-16 * abs(q):
                ok = True
                break
        if ok and abs(q - p) < 0.25 * abs(p) and q.imag > 0:
            p, s, ds = q, sn, min(2 * ds, 0.1)
        else:
            ds /= 2
            if ds < 1e-10:
                raise RuntimeError("single_mode: pole continuation failed")
    # argument principle on the upper half of the cut plane: exactly one zero there
    R = _sm_bound(alpha, a, b)
    eps, big = 1e-8 * math.sqrt(b), 1e8 * R
    rr = np.geomspace(eps, big, 40001)
    ph = np.linspace(0, math.pi, 20001)
    P = lambda z: z * z + a * z ** alpha + b
    cutv = rr[::-1] ** 2 + a * rr[::-1] ** alpha * complex(math.cos(math.pi * alpha), math.sin(math.pi * alpha)) + b
    z = np.concatenate([P(rr + 0j), P(big * np.exp(1j * ph[:-1])), cutv, P(eps * np.exp(1j * ph[::-1][1:])), P(rr[:1] + 0j)])
    n = np.sum(np.diff(np.unwrap(np.angle(z)))) / (2 * math.pi)
    if abs(n - 1) > 1e-3:
        raise RuntimeError(f"single_mode: argument principle gives {n} poles in the upper half, expected 1")
    return np.array([p, p.conjugate()])


def _sm_kernels(s, alpha, a, b, poles, hfac):
    """k0 = L^-1[1/(p P)], k1 = L^-1[1/P], k2 = L^-1[p/P] at times s > 0."""
    s = np.asarray(s, float)
    res = 1.0 / (2 * poles + a * alpha * poles ** alpha / poles)
    E = np.exp(np.outer(s, poles))
    k0 = (E @ (res / poles)).real + 1.0 / b
    k1 = (E @ res).real
    k2 = (E @ (res * poles)).real
    pk = poles[0]
    dstrip = min(math.pi / 2, math.pi - abs(np.angle(pk)))
    h = min(0.1, dstrip / 6) * hfac
    u0 = max(0.5 * math.log(b) - 40 / alpha - (10 / alpha if hfac < 1 else 0), -600.0 if hfac == 1 else -650.0)
    u1 = max(math.log(_sm_bound(alpha, a, b)) + 10, math.log(46 / s.min())) + (2 if hfac < 1 else 0)
    rr = np.exp(np.arange(u0, u1 + h, h))
    Pc = rr * rr + a * rr ** alpha * complex(math.cos(math.pi * alpha), math.sin(math.pi * alpha)) + b
    W = np.exp(-np.outer(s, rr)) * (h * rr)
    g1 = -(1 / Pc).imag / math.pi
    k0 += W @ (g1 / -rr)         # 1/p = -1/r on the cut
    k1 += W @ g1
    k2 += W @ (g1 * -rr)
    return k0, k1, k2


def _sm_cut(t, alpha, a, b, xi0, xidot0, steps, hfac):
    poles = _sm_poles(alpha, a, b)

    def kern(sv):
        sv = np.asarray(sv, float)
        k = [np.zeros(sv.size) for _ in range(3)]
        m = sv > 0
        if np.any(m):
            u, inv = np.unique(sv[m], return_inverse=True)
            kk = _sm_kernels(u, alpha, a, b, poles, hfac)
            for i in range(3):
                k[i][m] = kk[i][inv]
        k[2][sv == 0] = 1.0
        return k

    k0, k1, k2 = kern(t)
    # X = xi0/p + (xidot0 - b xi0/p)/P + sum_k e^{-p t_k} df_k/(p P)
    xi = xi0 + k1 * xidot0 - b * k0 * xi0
    xid = k2 * xidot0 - b * k1 * xi0
    for tk, df in steps:
        q0, q1, _ = kern(t - tk)
        xi += q0 * df
        xid += q1 * df
    return dict(xi=xi, xidot=xid)


def _sm_expm(t, alpha, a, b, xi0, xidot0, steps):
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


def _sm_talbot(t, alpha, a, b, xi0, xidot0, steps, setting):
    """mpmath.invertlaplace(method='talbot') of the transforms (independent of the FT code above)."""
    kappa, M0 = ((2.2, 30), (2.8, 45))[setting]
    R = _sm_bound(alpha, a, b)
    am, bm, alm = mp.mpf(a), mp.mpf(b), mp.mpf(alpha)
    x0, v0 = mp.mpf(xi0), mp.mpf(xidot0)

    def pw(p, e):
        return p ** e if e not in (0, 1) else (mp.mpf(1) if e == 0 else p)

    def P(p):
        return p * p + am * pw(p, alm) + bm

    def X(p):   # Caputo: (p xi0 + xidot0 + a p^(alpha-1) xi0) / P
        return (p * x0 + v0 + am * pw(p, alm) / p * x0) / P(p)

    def inv(fun, tt):
        M = int(math.ceil(kappa * R * tt)) + M0
        with mp.workdps(20):
            return float(mp.invertlaplace(fun, tt, method="talbot", degree=M))

    xi, xid = np.zeros(t.size), np.zeros(t.size)
    for n, tn in enumerate(t):
        if tn == 0:
            xi[n], xid[n] = xi0, xidot0
            continue
        if xi0 != 0 or xidot0 != 0:
            xi[n] = inv(X, tn)
            xid[n] = inv(lambda p: p * X(p) - x0, tn)
        for tk, df in steps:
            if tn > tk and df != 0:
                xi[n] += df * inv(lambda p: 1 / (p * P(p)), tn - tk)
                xid[n] += df * inv(lambda p: 1 / P(p), tn - tk)
    return dict(xi=xi, xidot=xid)
