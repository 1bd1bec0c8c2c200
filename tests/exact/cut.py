"""Method B: residues plus branch cut, in double precision.

The rigid mode phi0 (null vector of every g_i^T) decouples exactly, xi0'' = phi0^T tau /
(phi0^T M phi0).  The elastic part is written in the mesh deflections, d'' + Q F = G^T M^-1 tau
with Q = G^T M^-1 G, i.e. B(p) = p^2 I + Q diag(D_i(p)), and its kernels are inverted as residues
at the poles of det B on the principal sheet (found by Newton continuation in the damping from the
undamped poles and counted by the argument principle) plus the integral along both sides of the
cut on the negative real axis (explicit branches p^a = r^a e^{+-i pi a}), plus the 1/p term at
p = 0.  The scalar oscillator xi'' + a D^alpha xi + b xi = f is written separately (its own pole
search and cut quadrature), so that the train code and the modal code never share a mistake.
"""
from __future__ import annotations

import math

import numpy as np

from .common import integer_alpha, rigid_acceleration, single_mode_bound

__all__ = ["principal_poles", "train_cut", "single_mode_poles", "single_mode_cut"]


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


def principal_poles(S):
    """All poles of det B on the principal sheet (conjugates included)."""
    if integer_alpha(S):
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
            q, ok = _newton(lambda z, sn=sn: fs(z, sn), p)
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


def train_cut(S, t, steps, th0, om0, refine=False):
    """Response of the train: rigid mode in closed form plus the elastic kernels; refine = the
    second, finer cut quadrature of the check."""
    poles = principal_poles(S)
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
        acc = rigid_acceleration(S, dtau)
        sp = np.maximum(sk, 0.0)
        xi += 0.5 * acc * sp * sp
        xid += acc * sp
    T = (S.Minv[:, None] * G) @ np.linalg.inv(Q)     # theta_elastic = M^-1 G Q^-1 delta
    theta = np.outer(xi, S.phi0) + delta @ T.T
    omega = np.outer(xid, S.phi0) + ddot @ T.T
    return dict(theta=theta, omega=omega, delta=delta, force=force)


# the scalar oscillator: written separately from the train code above
def single_mode_poles(alpha, a, b):
    """The two poles (conjugate pair) of p^2 + a p^alpha + b on the principal sheet, 0 < alpha < 1."""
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
    R = single_mode_bound(alpha, a, b)
    eps, big = 1e-8 * math.sqrt(b), 1e8 * R
    rr = np.geomspace(eps, big, 40001)
    ph = np.linspace(0, math.pi, 20001)

    def P(z):
        return z * z + a * z ** alpha + b

    cutv = rr[::-1] ** 2 + a * rr[::-1] ** alpha * complex(math.cos(math.pi * alpha), math.sin(math.pi * alpha)) + b
    z = np.concatenate([P(rr + 0j), P(big * np.exp(1j * ph[:-1])), cutv, P(eps * np.exp(1j * ph[::-1][1:])),
                        P(rr[:1] + 0j)])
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
    u1 = max(math.log(single_mode_bound(alpha, a, b)) + 10, math.log(46 / s.min())) + (2 if hfac < 1 else 0)
    rr = np.exp(np.arange(u0, u1 + h, h))
    Pc = rr * rr + a * rr ** alpha * complex(math.cos(math.pi * alpha), math.sin(math.pi * alpha)) + b
    W = np.exp(-np.outer(s, rr)) * (h * rr)
    g1 = -(1 / Pc).imag / math.pi
    k0 += W @ (g1 / -rr)         # 1/p = -1/r on the cut
    k1 += W @ g1
    k2 += W @ (g1 * -rr)
    return k0, k1, k2


def single_mode_cut(t, alpha, a, b, xi0, xidot0, steps, hfac):
    """Response of the scalar oscillator from its kernels; hfac scales the cut quadrature step."""
    poles = single_mode_poles(alpha, a, b)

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


