"""Method A: fixed-Talbot Laplace inversion in mpmath at high precision.

Inverts the full 3x3 transform of the train (no modal or rigid-body split), so it shares nothing
with method B but the model.  The degree is tied to an a-priori bound on |Im p| of the poles times
the time (the mpmath default silently drops the lightly damped modes at large omega*t); every
value is computed on two different contours (degree, precision, time windows) and accepted only if
both agree.  The single mode uses mpmath's own ``invertlaplace`` Talbot routine instead, as a
cross-check independent of the fixed-Talbot code here.
"""
from __future__ import annotations

import math

import mpmath as mp
import numpy as np

from .common import single_mode_bound

__all__ = ["TALBOT_SETTINGS", "train_talbot", "single_mode_talbot"]

_OUT = ("theta", "omega", "delta", "force")
_NOUT = {"theta": 3, "omega": 3, "delta": 2, "force": 2}

#: the two contours of the check (setting 0, 1): (kappa, M0, window ratio, extra digits)
TALBOT_SETTINGS = (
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
    kappa, M0, ratio, extra = TALBOT_SETTINGS[setting]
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

            def erow(tm, step=step, M=M, xre=xre):   # e^{t p_k}, k = 0..M-1 (this window's nodes)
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


def train_talbot(S, t, steps, th0, om0, setting, dps):
    """Response of the train by fixed Talbot on contour setting 0 or 1, dps extra digits."""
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


def single_mode_talbot(t, alpha, a, b, xi0, xidot0, steps, setting):
    """mpmath.invertlaplace(method='talbot') of the transforms (independent of the FT code above)."""
    kappa, M0 = ((2.2, 30), (2.8, 45))[setting]
    R = single_mode_bound(alpha, a, b)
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
