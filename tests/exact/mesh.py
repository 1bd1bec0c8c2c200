"""Independent references for the nonlinear mesh (backlash, stiffness wave, transmission error).

Written apart from fracgear's contact solver: plain numbers in SI units, no fracgear import; the
train in its own coordinates θ, ω (3 shafts), the rigid rotation included.
- `elastic_backlash`: α = 0 (elastic meshes) with backlash, piecewise closed form. In each phase
  (which meshes touch which flank) the train is M θ'' + K θ = f, solved in its modes (cos/sin, and
  t² for the rigid ones); the phase ends where a mesh deflection reaches a flank, found on the
  closed form by bracketing and Brent's method.
- `piecewise_mesh`: α ∈ {0, 1} per mesh with backlash, force limit, damping bound and rectangular
  stiffness wave (no transmission error) under piecewise-constant torques. In each phase (per mesh:
  flank, force transmitted, limited or bounded, stiffness level) the train is linear with constant
  coefficients and is
  solved exactly by the matrix exponential of the phase; each phase ends at the first event
  (flank reached or left, force limit, damping bound, stiffness level change, torque switch), located
  by Brent's
  method on that exact solution after a search on a grid of 1/64 of the phase's fastest time scale
  with a cubic Hermite check for dips between the grid points. Accurate to rounding (about 1e-15 of
  the peak per event; nearly grazing impacts amplify it over a run).
- `ode_mesh`: α ∈ {0, 1} (elastic or viscous element, no memory) with backlash, force limit, damping
  bound, rectangular stiffness wave and transmission error, by scipy's DOP853 at tight tolerances with
  every discontinuity (flank reached, force limit, damping bound, stiffness level change) located as an
  event
  (about 1e-8 of the peak; each event is stepped over by an Euler step of 1e-13 s, whose error
  grows over a run with many events: the reference for the transmission error).

The element of mesh i on a flank is F_el = c·g + f_d with f_d = cα·g (α = 0, relaxed at g = 0) or
cα·g' (α = 1), g the contact deflection; the tooth force is s·F_el, 0 where that pulls (force limit),
and with the damping bound of mesh i (`Train(damping_bound=...)`, only with backlash)
s·(c·g + clip(f_d, −|c·g|, |c·g|)): the bounded phase, where σ·(f_d − c·g) > 0 on flank σ, has F = 2·s·c·g.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.integrate
import scipy.linalg
import scipy.optimize


class Train:
    """The train's data: M (3), G (3×2), per mesh c, cα, backlash b, driver (shaft, teeth), phase,
    contact ratio ε, stiffness ratio, STE amplitudes (3), damping bound (with backlash only)."""

    def __init__(self, J, r, c, c_alpha, backlash=(0.0, 0.0), teeth=(51, 19), phase=(0.0, 0.257),
                 contact_ratio=(1.7, 1.7), stiffness_ratio=(1.0, 1.0), ste=((0, 0, 0), (0, 0, 0)),
                 damping_bound=(False, False)):
        self.M = np.array([J[0], J[1] + J[2], J[3]], float)
        self.G = np.array([[r[0], 0.0], [-r[1], r[2]], [0.0, -r[3]]])
        self.c, self.ca = np.asarray(c, float), np.asarray(c_alpha, float)
        self.b = np.asarray(backlash, float)
        self.teeth, self.phase = teeth, phase
        self.levels = []
        for eps, ratio in zip(contact_ratio, stiffness_ratio):
            s1 = 1.0 / (1.0 + (eps - 1.0) * (ratio - 1.0))
            self.levels.append((eps - 1.0, s1, ratio * s1))   # (double-pair fraction, s one pair, s two pairs)
        self.ste = [np.asarray(a, float) for a in ste]
        self.bound = [bool(on) and b > 0 for on, b in zip(damping_bound, self.b)]

    def roll(self, i, theta, omega):
        """Roll position x (cycles) and its rate of mesh i."""
        sh = (0, 1)[i]
        z = self.teeth[i]
        return z * theta[sh] / (2 * math.pi) + self.phase[i], z * omega[sh] / (2 * math.pi)

    def factor(self, i, x):
        frac, s1, s2 = self.levels[i]
        return s2 if (x - math.floor(x)) < frac and s2 != s1 else s1

    def error(self, i, x):
        k = np.arange(1, 4)
        return (float(self.ste[i] @ np.sin(2 * math.pi * k * x)),
                float(self.ste[i] @ (2 * math.pi * k * np.cos(2 * math.pi * k * x))))


def _modal(M, K):
    """Mass-normalised modes of K φ = w² M φ; w² below a relative 1e-9 set to 0 (rigid)."""
    w2, phi = scipy.linalg.eigh(K, np.diag(M))
    w2 = np.where(w2 < 1e-9 * max(w2.max(), 1.0), 0.0, w2)
    return w2, phi


def elastic_backlash(train: Train, tau, t_out, theta0, omega0, events_out=None):
    """θ, ω, δ, F (rows at t_out) of the α = 0 train (element stiffness c + cα) with backlash."""
    M, G = train.M, train.G
    k = train.c + train.ca
    b2 = train.b / 2
    tau = np.asarray(tau, float)

    def phase_of(d, v):
        """Per mesh +1 front, 0 gap, −1 back; on a flank edge the side the motion goes to."""
        out = []
        for i in range(2):
            if b2[i] == 0 or d[i] > b2[i] or (d[i] == b2[i] and v[i] > 0):
                out.append(1)
            elif d[i] < -b2[i] or (d[i] == -b2[i] and v[i] < 0):
                out.append(-1)
            else:
                out.append(0)
        return tuple(out)

    def solution(sides, th0, om0):
        K = np.zeros((3, 3))
        f = tau.copy()
        for i, s in enumerate(sides):
            if s != 0:
                K += k[i] * np.outer(G[:, i], G[:, i])
                f += G[:, i] * k[i] * s * b2[i]          # F = k (δ − s b/2)
        w2, phi = _modal(M, K)
        q0, v0, p = phi.T @ (M * th0), phi.T @ (M * om0), phi.T @ f
        w = np.sqrt(w2)

        def at(t):
            t = np.atleast_1d(t)[:, None]
            rigid = w2 == 0
            ws = np.where(rigid, 1.0, w)
            qs = np.where(rigid, 0.0, p / np.where(rigid, 1.0, w2))
            q = np.where(rigid, q0 + v0 * t + p * t * t / 2, qs + (q0 - qs) * np.cos(ws * t) + v0 / ws * np.sin(ws * t))
            qd = np.where(rigid, v0 + p * t, -(q0 - qs) * ws * np.sin(ws * t) + v0 * np.cos(ws * t))
            return q @ phi.T, qd @ phi.T
        return at, w.max()

    def forces(sides, d):
        return np.array([k[i] * (d[i] - s * b2[i]) if s != 0 else 0.0 for i, s in enumerate(sides)])

    t_out = np.asarray(t_out, float)
    out = np.zeros((len(t_out), 10))
    t0, th, om = 0.0, np.asarray(theta0, float), np.asarray(omega0, float)
    sides = phase_of(G.T @ th, G.T @ om)
    j = 0
    while j < len(t_out):
        at, wmax = solution(sides, th, om)
        # the end of the phase: the first time a mesh with backlash reaches one of its flank edges
        dt = 0.05 / max(wmax, 1e3)
        grid = np.arange(dt / 64, t_out[-1] - t0 + 2 * dt, dt)
        d = at(grid)[0] @ G
        t_event = None
        for i in range(2):
            for edge in ((b2[i], -b2[i]) if b2[i] > 0 else ()):
                f = d[:, i] - edge
                hit = np.nonzero(np.sign(f) != np.sign(f[0]))[0]
                if len(hit):
                    def gap(t, i=i, edge=edge, at=at):
                        return (G.T @ at(t)[0][0])[i] - edge

                    te = scipy.optimize.brentq(gap, grid[hit[0] - 1], grid[hit[0]], xtol=1e-16, rtol=1e-15)
                    t_event = te if t_event is None else min(t_event, te)
        stop = math.inf if t_event is None else t0 + t_event
        while j < len(t_out) and t_out[j] <= stop:
            x, v = at(t_out[j] - t0)
            dj = G.T @ x[0]
            out[j] = [*x[0], *v[0], *dj, *forces(sides, dj)]
            j += 1
        if t_event is None:
            break
        x, v = at(t_event)
        t0, th, om = t0 + t_event, x[0], v[0]
        xa, va = at(t_event + 1e-12)          # just past the edge: the phase the motion enters
        sides = phase_of(G.T @ xa[0], G.T @ va[0])
        if events_out is not None:
            events_out.append(t0)
    return out


def ode_mesh(train: Train, alpha, tau, t_out, theta0, omega0, rtol=1e-12):
    """θ, ω, δ, F and the contact state (rows at t_out) for α = 0 or 1 (per mesh) by DOP853 with events."""
    M, G = train.M, train.G
    b2 = train.b / 2
    tau = np.asarray(tau, float)

    def mesh(i, th, om):
        """(d, g, g', F_el, side, the bounded s·(c·g + clip(f_d)), s·(f_d − c·g)) of mesh i."""
        x, xd = train.roll(i, th, om)
        e, de = train.error(i, x)
        d = G[:, i] @ th - e
        v = G[:, i] @ om - de * xd
        s = train.factor(i, x)
        if b2[i] == 0:
            side = 1
            g = d
        elif d > b2[i]:
            side, g = 1, d - b2[i]
        elif d < -b2[i]:
            side, g = -1, d + b2[i]
        else:
            return d, 0.0, 0.0, 0.0, 0, 0.0, 0.0
        el, fd = train.c[i] * g, train.ca[i] * (g if alpha[i] == 0 else v)
        return d, g, v, s * (el + fd), side, s * (el + min(max(fd, -abs(el)), abs(el))), s * (fd - el)

    def force(i, th, om):
        d, g, v, fel, side, bounded, _ = mesh(i, th, om)
        if side == 0 or (b2[i] > 0 and side * fel < 0):
            return 0.0
        return bounded if train.bound[i] else fel

    def rhs(t, y):
        th, om = y[:3], y[3:]
        F = np.array([force(0, th, om), force(1, th, om)])
        return np.concatenate((om, (tau - G @ F) / M))

    def make_events():
        evs = []
        for i in range(2):
            if b2[i] > 0:
                for edge in (b2[i], -b2[i]):
                    evs.append(lambda t, y, i=i, edge=edge: mesh(i, y[:3], y[3:])[0] - edge)
                # the force limit: the element's force against its flank changes sign (gap: +1)
                evs.append(lambda t, y, i=i: (lambda m: m[4] * m[3] if m[4] else 1.0)(mesh(i, y[:3], y[3:])))
            if train.bound[i]:
                # the damping bound: f_d − c·g changes sign (gap: −1)
                evs.append(lambda t, y, i=i: (lambda m: m[4] * m[6] if m[4] else -1.0)(mesh(i, y[:3], y[3:])))
            frac, s1, s2 = train.levels[i]
            if s1 != s2:
                evs.append(lambda t, y, i=i, frac=frac: math.sin(math.pi * train.roll(i, y[:3], y[3:])[0])
                           * math.sin(math.pi * (train.roll(i, y[:3], y[3:])[0] - frac)))
        for e in evs:
            e.terminal = True
        return evs

    t_out = np.asarray(t_out, float)
    y = np.concatenate((theta0, omega0)).astype(float)
    t = 0.0
    rows = np.zeros((len(t_out), 12))
    j = 0
    while j < len(t_out):
        # step past the event just found so that it is not found again at the start
        sol = scipy.integrate.solve_ivp(rhs, (t, t_out[-1]), y, method="DOP853", rtol=rtol, atol=1e-15,
                                        dense_output=True, events=make_events() or None, first_step=1e-9)
        t_stop = sol.t[-1]
        while j < len(t_out) and t_out[j] <= t_stop:
            yy = sol.sol(t_out[j])
            th, om = yy[:3], yy[3:]
            F = [force(i, th, om) for i in range(2)]
            sides = [mesh(i, th, om)[4] if F[i] != 0 or b2[i] == 0 else 0 for i in range(2)]
            rows[j] = [*th, *om, *(G.T @ th), *F, *sides]
            j += 1
        if sol.status != 1:
            break
        t, y = t_stop, sol.y[:, -1]
        # nudge past the discontinuity
        t_next = t + 1e-13
        y = y + 1e-13 * rhs(t, y)
        t = t_next
    return rows


def piecewise_mesh(train: Train, alpha, torque_steps, t_out, theta0, omega0, max_events=100_000):
    """θ, ω, δ, F and the contact state (rows at t_out, as `ode_mesh`) for α ∈ {0, 1} per mesh, no
    transmission error, elements relaxed with g(0) = 0; torque_steps: [(t_k, τ_k)], τ jumps to τ_k at
    t_k (zero before the first), held."""
    M, G = train.M, train.G
    b2 = train.b / 2
    if any(np.any(a) for a in train.ste):
        raise ValueError("piecewise_mesh: no transmission error (use ode_mesh)")
    steps = sorted((float(tk), np.asarray(v, float)) for tk, v in torque_steps)

    def torque(t):
        out = np.zeros(3)
        for tk, v in steps:
            if tk <= t:
                out = v
        return out

    def phase_of(z):
        """Per mesh (side, state, stiffness factor) of the state z = (θ, ω, 1); state 0 the force limited
        to 0 (or apart), 1 transmitting F_el, 2 bounded (F = 2·s·c·g)."""
        out = []
        for i in range(2):
            d, v = G[:, i] @ z[:3], G[:, i] @ z[3:6]
            x = train.roll(i, z[:3], z[3:6])[0]
            s = train.factor(i, x)
            if b2[i] == 0 or d > b2[i]:
                side = 1
            elif d < -b2[i]:
                side = -1
            else:
                out.append((0, False, s))
                continue
            g = d - side * b2[i]
            el, fd = train.c[i] * g, train.ca[i] * (g if alpha[i] == 0 else v)
            if b2[i] > 0 and side * (el + fd) < 0:
                state = 0
            elif train.bound[i] and side * (fd - el) > 0:
                state = 2
            else:
                state = 1
            out.append((side, state, s))
        return tuple(out)

    def generator(phase, tau):
        """d/dt z = A z, z = (θ, ω, 1)."""
        A = np.zeros((7, 7))
        A[0:3, 3:6] = np.eye(3)
        A[3:6, 6] = tau / M
        for i, (side, state, s) in enumerate(phase):
            if not state:
                continue
            gi = G[:, i]
            if state == 2:          # bounded: F = 2 s c g
                k, dash = 2.0 * s * train.c[i], 0.0
            else:
                k = s * (train.c[i] + (train.ca[i] if alpha[i] == 0 else 0.0))
                dash = s * train.ca[i] if alpha[i] == 1 else 0.0
            # F = k (gᵀθ − side b/2) + dash gᵀω
            A[3:6, 0:3] -= np.outer(gi, gi) * k / M[:, None]
            A[3:6, 3:6] -= np.outer(gi, gi) * dash / M[:, None]
            A[3:6, 6] += gi * k * side * b2[i] / M
        return A

    def quantities(phase, z0):
        """Rows r (linear in z) and edges: the phase holds while r·z stays on the side of the edge it has at
        the start; the stiffness level through the roll position, the force limit through F_el, the
        damping bound through f_d − c·g."""
        rows = []
        for i, (side, _, _) in enumerate(phase):
            gi = np.concatenate((G[:, i], np.zeros(4)))
            if b2[i] > 0:
                rows += [(gi, b2[i]), (gi, -b2[i])]
                if side != 0:
                    fel = train.c[i] * gi + (train.ca[i] * gi if alpha[i] == 0 else
                                             train.ca[i] * np.concatenate((np.zeros(3), G[:, i], [0.0])))
                    fel = fel.copy()
                    fel[6] = -(train.c[i] + (train.ca[i] if alpha[i] == 0 else 0.0)) * side * b2[i]
                    rows.append((fel, 0.0))
                    if train.bound[i]:
                        el = train.c[i] * gi
                        el[6] = -train.c[i] * side * b2[i]
                        rows.append((fel - 2.0 * el, 0.0))     # f_d − c·g = F_el − 2·c·g
            frac, s1, s2 = train.levels[i]
            if s1 != s2:
                sh, z = (0, 1)[i], train.teeth[i]
                roll = np.zeros(7)
                roll[sh], roll[6] = z / (2 * math.pi), train.phase[i]
                x = roll @ z0
                n = math.floor(x)
                for edge in ((n, n + frac) if x - n < frac else (n + frac, n + 1)):
                    rows.append((roll, edge))
        return rows

    def dip(qa, qb, da, db):
        """Whether the cubic Hermite interpolant of values qa, qb > 0 and slopes da, db on [0, 1] comes
        within 5 % of its variation of 0."""
        u = np.linspace(0.0, 1.0, 33)
        cubic = (qa * (1 + 2 * u) * (1 - u) ** 2 + da * u * (1 - u) ** 2 + qb * u * u * (3 - 2 * u)
                 - db * u * u * (1 - u))
        return cubic.min() < 0.05 * (abs(qb - qa) + abs(da) + abs(db))

    def rate_scale(A):
        lam = np.abs(np.linalg.eigvals(A))
        fast = lam.max()
        return 1.0 / fast if fast > 0 else math.inf

    t_out = np.asarray(t_out, float)
    rows_out = np.zeros((len(t_out), 12))
    z = np.concatenate((np.asarray(theta0, float), np.asarray(omega0, float), [1.0]))
    probe = z                   # where the phase and the sides of its quantities are read
    t0, j, events = 0.0, 0, 0
    switches = [tk for tk, _ in steps]
    while j < len(t_out):
        phase = phase_of(probe)
        A = generator(phase, torque(t0))
        nxt = min([tk for tk in switches if tk > t0] + [t_out[-1] + 1e-3])
        horizon = nxt - t0
        dt = min(horizon, 2 * math.pi / 64 * rate_scale(A))
        step = scipy.linalg.expm(A * dt)
        quant = quantities(phase, probe)
        sides = [np.sign(r @ probe - e) for r, e in quant]

        def value(t, r, e, zs=z, A=A):
            return r @ (scipy.linalg.expm(A * t) @ zs) - e

        t_event, s, za = None, 0.0, z
        while t_event is None and s < horizon:
            h = min(dt, horizon - s)
            zb = step @ za if h == dt else scipy.linalg.expm(A * h) @ za
            for (r, e), sg in zip(quant, sides):
                if sg == 0:
                    continue
                lo = hi = None
                if sg * (r @ zb - e) <= 0:
                    lo, hi = s, s + h
                elif dip(sg * (r @ za - e), sg * (r @ zb - e), sg * (r @ (A @ za)) * h, sg * (r @ (A @ zb)) * h):
                    sub = np.linspace(0.0, h, 9)      # a dip between the grid points suspected: a finer look
                    vals = [sg * value(s + u, r, e) for u in sub[1:-1]]
                    k = next((m for m, v in enumerate(vals) if v <= 0), None)
                    if k is not None:
                        lo, hi = s + sub[k], s + sub[k + 1]
                if lo is not None and lo == 0.0:   # on the edge at the start: from just past it
                    lo = 1e-6 * dt
                if lo is not None and sg * value(lo, r, e) > 0:
                    te = scipy.optimize.brentq(lambda t, r=r, e=e: value(t, r, e), lo, hi, xtol=1e-24,
                                               rtol=8.9e-16)
                    t_event = te if t_event is None else min(t_event, te)
            s += h
            za = zb
        stop = t0 + (horizon if t_event is None else t_event)
        while j < len(t_out) and t_out[j] <= stop:
            zz = scipy.linalg.expm(A * (t_out[j] - t0)) @ z
            th, om = zz[:3], zz[3:6]
            F, contact = [], []
            for i, (side, state, sfac) in enumerate(phase):
                g = G[:, i] @ th - side * b2[i]
                if state == 2:
                    F.append(2.0 * sfac * train.c[i] * g)
                elif state:
                    F.append(sfac * (train.c[i] * g + train.ca[i] * (g if alpha[i] == 0 else G[:, i] @ om)))
                else:
                    F.append(0.0)
                contact.append(side if state else 0)
            rows_out[j] = [*th, *om, *(G.T @ th), *F, *contact]
            j += 1
        if t_event is None:
            z = probe = scipy.linalg.expm(A * horizon) @ z
            t0 = nxt
            continue
        events += 1
        if events > max_events:
            raise RuntimeError("piecewise_mesh: too many events")
        # the phase entered is read just past the event on the old phase's solution (the quantity that
        # crosses on its new side, the others continuous)
        probe = scipy.linalg.expm(A * (t_event + 1e-6 * dt)) @ z
        z = scipy.linalg.expm(A * t_event) @ z
        t0 += t_event
    return rows_out
