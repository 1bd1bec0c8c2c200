"""The memory solver for the nonlinear mesh: backlash, a stiffness wave, a transmission error.

Mesh i's element acts on the contact deflection g_i, the dead zone of d_i = δ_i − e_i(x_i) (e the
static transmission error at roll position x_i) with the half-clearance b_i/2:
    g = d − b/2 (front flank, d > b/2),  0 (separated),  d + b/2 (back flank, d < −b/2),
and the tooth force is F_i = s_i(x_i)·F_el,i with F_el = c·g + cα·D^α g (the kernel of
`kernels.soe_kernel` on g: φ' = −z φ + g'), limited so that it never pulls the flanks together:
F = 0 when F_el has the wrong sign for the flank (the element relaxing faster than the teeth
separate, as in Modelica's ElastoBacklash). The element's memory (φ) keeps evolving with g' = 0
while the teeth are apart: it relaxes with its own rates, and a new contact meets what is left of
it (docs/model.md, "Mesh nonlinearity"). A mesh with backlash 0 is the linear two-sided mesh.

Between events (a flank opens or closes, the force limit engages or releases, a stiffness level
changes) the system is linear with constant coefficients and is advanced exactly with the matrix
exponential of its mode. Events are located by bisection on cached propagators of h/2^k, down to
the event tolerance, so the cost per step does not depend on the history. The transmission error
enters as a known displacement, quadratic in time over each internal step (its value and rate at
the start, aimed at e at the predicted roll position at the end), which is second order in the
internal step for the motion and for the force (its viscous part sees the rate).
"""
from __future__ import annotations

import contextlib
import math
from collections import OrderedDict

import numpy as np

from ..model.mesh import excitations
from .base import HUGE, mesh_values
from .linalg import expm
from .memory import MemoryCore
from .settings import EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE, TOLERANCE

MAX_LEVEL = 52   # the deepest bisection level: pieces of h/2^52


class ContactStepper(MemoryCore):
    """The memory solver with backlash, a mesh-stiffness wave and a transmission error.

    Augmented state y = (e (ne), off (2), off' (2), off'' (2), τ (3), g0 (2), 1): e = (δ, v, φ) as
    in `MemoryStepper`, off the transmission error, off' its rate, off'' (held) its second
    derivative over the internal step, g0 the
    contact deflection at t = 0 (where the kernel's slow part is measured from). A mode is
    (side, transmits, stiffness level) per mesh; the propagators are cached per (mode, level k,
    step size), with the 9-digit rounding rule of `MemoryStepper._propagator`.
    """

    MAX_PIECES = 65536  # internal steps per step at most (beyond: refused; the native FMU's GEAR_MAX_PIECES)
    CORRECTED_CACHE_SIZE = 256  # corrected propagators per (mode, level, exact h), for steps off the 9-digit grid
    LADDERS = 64      # modes × step sizes whose propagators per level are kept (LRU)

    def __init__(self, train, *, tolerance: float = TOLERANCE.default,
                 event_tolerance: float = EVENT_TOLERANCE.default,
                 steps_per_mesh_cycle: int = STEPS_PER_MESH_CYCLE.default, theta0=(0, 0, 0), omega0=(0, 0, 0),
                 quasi_static_tau=None) -> None:
        # the mesh's excitation and clearance first: the quasi-static start of the base depends on them
        self.excitations = excitations(train)
        self.half_gap = np.array([train.backlash_1, train.backlash_2]) / 2
        self.two_sided = self.half_gap == 0.0
        super().__init__(train, tolerance=tolerance, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self.event_tolerance = EVENT_TOLERANCE.check(event_tolerance)
        self.steps_per_mesh_cycle = STEPS_PER_MESH_CYCLE.check(steps_per_mesh_cycle)
        self._build_rows()
        theta_in = self.theta_in_initial
        ne, y = self.ne, np.zeros(self.na)
        y[0:2] = self.delta_initial
        y[2:4] = mesh_values(self.G, self.omega_initial)
        self.theta_r = theta_in - self.W[0] @ self.delta_initial
        self.omega_r = self.rigid_mode @ (self.mass * self.omega_initial) / self.rigid_mass
        x = self._positions(y, self.theta_r)
        y[ne:ne + 2] = [m.error(xi) for m, xi in zip(self.excitations, x)]
        d = y[0:2] - y[ne:ne + 2]
        y[self.G0:self.G0 + 2] = np.where(self.two_sided, d, np.sign(d) * np.maximum(np.abs(d) - self.half_gap, 0.0))
        y[-1] = 1.0
        self.y = y
        self.f = 0.0
        self.has_ste = any(m.has_ste for m in self.excitations)
        self._excited = [m for m in self.excitations if m.varies or m.has_ste]   # roll-indexed excitation
        self._maps = OrderedDict()     # (mode, rounded h) -> expm rows per level (None: not yet needed)
        self._props = OrderedDict()    # (mode, level, exact h) -> propagator rows
        self._rows = {}                # mode -> force rows
        self._ynew = np.empty_like(y)  # the state at the end of a piece (swapped with y when accepted)
        # the element is relaxed at t = 0: its force is the spring part c·g0, so the flank with g0 ≠ 0 transmits
        g0 = y[self.G0:self.G0 + 2]
        self.mode = tuple((1 if self.two_sided[i] or g0[i] > 0 else (-1 if g0[i] < 0 else 0),
                           bool(self.two_sided[i] or g0[i] != 0), m.level(x[i]))
                          for i, m in enumerate(self.excitations))
        self.events = 0                # mesh events located so far (diagnostics)
        self._write_outputs([m.factors[level] * c * g if transmits else 0.0 for m, c, g, (_, transmits, level)
                             in zip(self.excitations, train.stiffnesses, g0, self.mode)])

    # --- the system ------------------------------------------------------------------------
    def _build_rows(self):
        """The rows of the element forces and of the event quantities as maps of y."""
        tr, G = self.train, self.G
        c, ca = tr.stiffnesses, tr.c_alphas
        sizes = [len(k.rates) for k in self.kernels]
        ne = 4 + sum(sizes)
        self.ne, self.na = ne, ne + 12
        self.OFF, self.RATE, self.CURV, self.TAU, self.G0 = ne, ne + 2, ne + 4, ne + 6, ne + 9
        self.nprop = ne + 4             # propagated rows: e, off, off
        self.phi = []
        # fel[i][side]: F_el of mesh i against that flank (side +1 front, −1 back), unit stiffness factor
        self.fel = np.zeros((2, 2, self.na))
        start = 4
        for i, k in enumerate(self.kernels):
            sl = slice(start, start + sizes[i])
            self.phi.append(sl)
            for j, side in enumerate((1, -1)):
                row = self.fel[i, j]
                stiff = c[i] + ca[i] * k.spring
                row[i], row[self.OFF + i] = stiff, -stiff
                row[-1] = -stiff * side * self.half_gap[i]
                row[self.G0 + i] = -ca[i] * k.spring
                row[2 + i], row[self.RATE + i] = ca[i] * k.dashpot, -ca[i] * k.dashpot
                row[sl] = ca[i] * k.weights
            start += sizes[i]
        self.H = G.T @ self.MinvG
        # event quantities q = Q·y: d_1, d_2, F_el front/back of mesh 1, of mesh 2, Wδ of the drivers
        Q = np.zeros((8, self.na))
        Q[0:2, 0:2] = np.eye(2)
        Q[0:2, self.OFF:self.OFF + 2] = -np.eye(2)
        Q[2:6] = self.fel.reshape(4, self.na)
        for i, m in enumerate(self.excitations):
            Q[6 + i, 0:2] = self.W[m.shaft]
        self.Q = Q

    def _force_rows(self, mode):
        """F = rows·y (2 × na) in `mode` (cached per mode)."""
        rows = self._rows.get(mode)
        if rows is None:
            rows = np.zeros((2, self.na))
            for i, (side, transmits, level) in enumerate(mode):
                if transmits:
                    rows[i] = self.excitations[i].factors[level] * self.fel[i, 0 if side > 0 else 1]
            self._rows[mode] = rows
        return rows

    def _generator(self, mode):
        """d/dt y = A·y in `mode` (rows of the constant slots are 0)."""
        na = self.na
        A = np.zeros((na, na))
        A[0:2, 2:4] = np.eye(2)
        A[2:4] = -self.H @ self._force_rows(mode)
        A[2:4, self.TAU:self.TAU + 3] += self.MinvG.T
        for i, (side, _, _) in enumerate(mode):
            sl = self.phi[i]
            A[sl, sl] = -np.diag(self.kernels[i].rates)
            if side != 0:               # the element follows g' = v − off' while a flank touches
                A[sl, 2 + i], A[sl, self.RATE + i] = 1.0, -1.0
        A[self.OFF:self.OFF + 2, self.RATE:self.RATE + 2] = np.eye(2)
        A[self.RATE:self.RATE + 2, self.CURV:self.CURV + 2] = np.eye(2)
        return A

    def _propagator(self, mode, level, h):
        """Rows of y ↦ y(t + h/2^level) for e, off and off' in `mode` (cached, LRU)."""
        key = float(f"{h:.9g}")
        if h != key:
            k = (mode, level, h)
            P = self._props.get(k)
            if P is not None:
                self._props.move_to_end(k)
                return P
        mk = (mode, key)
        levels = self._maps.get(mk)
        if levels is None:
            levels = self._maps[mk] = [None] * (MAX_LEVEL + 1)
            if len(self._maps) > self.LADDERS:
                self._maps.popitem(last=False)
        else:
            self._maps.move_to_end(mk)
        E = levels[level]
        if E is None:
            E = levels[level] = expm(self._generator(mode) * math.ldexp(key, -level))[:self.nprop]
        if h == key:
            return E
        P = self._props[k] = E + math.ldexp(h - key, -level) * (E @ self._generator(mode))
        if len(self._props) > self.CORRECTED_CACHE_SIZE:
            self._props.popitem(last=False)
        return P

    # --- events ----------------------------------------------------------------------------
    def _positions(self, y, theta_r):
        """Roll positions x of both meshes (cycles)."""
        return [m.position(self.rigid_mode[m.shaft] * theta_r + self.W[m.shaft] @ y[0:2]) for m in self.excitations]

    def _classify(self, y, theta_r):
        """The mode the state y is in: per mesh (side, transmits, stiffness level)."""
        q = self.Q @ y
        out = []
        for i, m in enumerate(self.excitations):
            if self.two_sided[i]:
                side, transmits = 1, True
            elif q[i] > self.half_gap[i]:
                side, transmits = 1, q[2 + 2 * i] >= 0.0
            elif q[i] < -self.half_gap[i]:
                side, transmits = -1, q[3 + 2 * i] <= 0.0
            else:
                side, transmits = 0, False
            level = m.level(m.position(self.rigid_mode[m.shaft] * theta_r + q[6 + i])) if m.varies else 0
            out.append((side, bool(transmits), level))
        return tuple(out)

    def _start_level(self, h):
        """Internal steps 2^level per step: a stiffness zone or 1/steps_per_mesh_cycle of a cycle at most."""
        level = 0
        for m in self._excited:
            limit = min(0.5 * m.zone(), 1.0 / self.steps_per_mesh_cycle)
            speed = abs(self.rigid_mode[m.shaft] * self.omega_r + self.W[m.shaft] @ self.y[2:4]) \
                + abs(self.rigid_mode[m.shaft] * self.f) * h
            advance = m.teeth * speed * h / (2 * math.pi)
            if advance > limit:
                level = max(level, math.ceil(math.log2(advance / limit)))
        return min(level, MAX_LEVEL)

    def _aim_error(self, y, theta_r, dt):
        """Set off' to the rate of e now and off'' so that off reaches e at the roll position
        predicted for t + dt (from θ, ω and the acceleration now)."""
        ne = self.ne
        F = self._force_rows(self.mode) @ y
        acc = -self.H @ F + self.MinvG.T @ y[self.TAU:self.TAU + 3]
        for i, m in enumerate(self.excitations):
            if m.has_ste:
                sh = m.shaft
                theta = self.rigid_mode[sh] * theta_r + self.W[sh] @ y[0:2]
                omega = self.rigid_mode[sh] * self.omega_r + self.W[sh] @ y[2:4]
                alpha = self.rigid_mode[sh] * self.f + self.W[sh] @ acc
                target = m.error(m.position(theta + dt * omega + 0.5 * dt * dt * alpha))
                rate = m.error_slope(m.position(theta)) * m.teeth * omega / (2 * math.pi)
                y[self.RATE + i] = rate
                y[self.CURV + i] = 2.0 * (target - y[ne + i] - rate * dt) / (dt * dt)

    # --- stepping --------------------------------------------------------------------------
    def _advance(self, h, tau):
        t = tau.tolist()
        if t != self._tau:
            self._tau = t
            self.f = self._rigid_acceleration(*t)
            self.y[self.TAU:self.TAU + 3] = t
            self._huge_load = not sum(map(abs, t)) < HUGE
        huge = self._huge_load or self._huge_state
        # expected overflow near the float range (see MemoryStepper._advance): one piece, no events
        level = 0 if huge else self._start_level(h)
        if (1 << level) > self.MAX_PIECES:
            raise ValueError(f"step size h = {h!r} s: at this speed the stiffness wave or transmission error would "
                             f"need {1 << level} internal steps (steps_per_mesh_cycle = {self.steps_per_mesh_cycle} "
                             f"per mesh cycle); valid: at most {self.MAX_PIECES}, i.e. steps of about "
                             f"{h * self.MAX_PIECES / (1 << level):.3g} s or less")
        deepest = (0 if huge or h <= self.event_tolerance
                   else min(MAX_LEVEL, math.ceil(math.log2(h / self.event_tolerance))))
        with np.errstate(over="ignore", invalid="ignore") if huge else contextlib.nullcontext():
            for _ in range(1 << level):
                self._piece(h, level, max(level, deepest))
            self._write_outputs(self._force_rows(self.mode) @ self.y)
            self._huge_state = not np.abs(self.outputs).max() < HUGE

    def _piece(self, h, level, deepest):
        """Advance by h/2^level; on a mode change inside, bisect down to `deepest`."""
        dt = math.ldexp(h, -level)
        y = self.y
        if self.has_ste:
            self._aim_error(y, self.theta_r, dt)
        P = self._propagator(self.mode, level, h)
        ynew, n = self._ynew, self.nprop
        np.dot(P, y, out=ynew[:n])
        ynew[n:] = y[n:]
        theta_r = self.theta_r + dt * self.omega_r + 0.5 * dt * dt * self.f
        mode = self._classify(ynew, theta_r)
        if mode == self.mode or level >= deepest or not math.isfinite(ynew[0]):
            if mode != self.mode:
                self.events += 1
            self._ynew, self.y = y, ynew
            self.theta_r, self.omega_r, self.mode = theta_r, self.omega_r + dt * self.f, mode
        else:
            self._piece(h, level + 1, deepest)
            self._piece(h, level + 1, deepest)

    def _write_outputs(self, force):
        y = self.y
        theta_in = self.theta_r + self.W[0] @ y[0:2]
        omega = self.rigid_mode * self.omega_r + self.W @ y[2:4]
        self._set_outputs(theta_in, omega, y[0:2], force)

    def _contacts(self, force: list[float]) -> list[int]:
        """Per mesh: 1 front flank transmitting, 0 separated (or force limited to 0), −1 back flank."""
        return [(1 if f >= 0 else -1) if two else (side if transmits else 0)
                for two, f, (side, transmits, _) in zip(self.two_sided, force, self.mode)]

    def _quasi_static_deflection(self, tau: np.ndarray) -> np.ndarray:
        """The deflection of the quasi-static state of torques tau on top of theta0: the static force
        through the flank it loads, at the stiffness and transmission error of the initial roll positions."""
        F = self.static_map @ tau
        theta = self._angles(self.theta_in_initial, self.delta_initial)
        out = np.zeros(2)
        for i, m in enumerate(self.excitations):
            x = m.position(theta[m.shaft])
            c = self.train.stiffnesses[i] * m.factors[m.level(x)]
            out[i] = F[i] / c + math.copysign(self.half_gap[i], F[i]) * (F[i] != 0) + m.error(x)
        return out

    # --- state -----------------------------------------------------------------------------
    def _signature(self):
        return {**super()._signature(), "event_tolerance": self.event_tolerance,
                "steps_per_mesh_cycle": self.steps_per_mesh_cycle}

    def _memory(self):
        return {"y": self.y[:self.TAU].copy(), "g0": self.y[self.G0:self.G0 + 2].copy(),
                "rigid": np.array([self.theta_r, self.omega_r]),
                "mode": np.array([v for m in self.mode for v in m], dtype=float), "events": self.events}

    def _restore(self, m):
        self.y[:self.TAU] = m["y"]
        self.y[self.G0:self.G0 + 2] = m["g0"]
        self.theta_r, self.omega_r = (float(v) for v in m["rigid"])
        v = [int(x) for x in m["mode"]]
        self.mode = tuple((v[3 * i], bool(v[3 * i + 1]), v[3 * i + 2]) for i in range(2))
        self.events = int(m["events"])
        self._huge_state = not np.abs(self.y).max() < HUGE

