"""The modes of the contact solver (`fracgear.solvers.contact.ContactStepper`): the augmented state, and per
mode its generator, event rows, energy forms and natural frequency, the spectral bound ρ that sizes the
Taylor series, and the caches of propagators and heat-flow integrals per (mode, rounded step size) and level.

A mode is (side, transmits, stiffness level) per mesh and the states of the shafts (docs/model.md §9, §10);
between events the train is linear with constant coefficients, d/dt y = A·y. The propagators of a piece of
key/2^level come from the Taylor series of A at the bracket level (ρ·length ≤ 1) and are squared up above
it; with a transmission error (energy_dissipated as the heat flow's integral, `ContactStepper.energy`)
beside each one the exact integral of the heat flow over the same piece, y₀ᵀ·X·y₀ with
X = ∫ e^{Aᵀt}·H·e^{At} dt, from the Taylor series of that integral and X(2L) = X(L) + E(L)ᵀ·X(L)·E(L).
"""
from __future__ import annotations

import math
from collections import OrderedDict
from typing import NamedTuple

import numpy as np
import scipy.sparse

from ..model.mesh import TWO_PI, excitations
from .energy import add_element, add_kinetic, add_symmetric
from .events import MAX_TERMS, SAMPLES, mesh_quantities, taylor_terms
from .linalg import expm, one_blas_thread
from .losses import STUCK, Losses
from .memory import MemoryCore
from .settings import EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE

MAX_LEVEL = 52              # the deepest level of an internal piece: h/2^52
PIECES_PER_PERIOD = 8       # with backlash: internal pieces of at most 1/8 of the mode's fastest natural period
BRACKET_REACH = 1.0         # a bracket piece: ρ·length ≤ 1 (ρ the spectral bound of the generators)
SIGN_FLOOR = 1e-18          # m: the force-sign hysteresis of a two-sided lossy mesh, c_i·1e-18 m (3.5e-9 N for
                            # Table 1: 1e4 times the rounding of the force at 1e-6 m deflection)


class _Mode(NamedTuple):
    """What a mode's pieces need, cached per mode."""

    A: np.ndarray           # the generator, d/dt y = A·y
    sparse: object          # A as a scipy.sparse CSR matrix (the Taylor series of the propagators)
    Q: np.ndarray           # (nq, na): the event quantities Q·y (the break-away rows are the mode's own)
    R: np.ndarray           # (2·nq, na): the event quantities Q·y and their rates Q·A·y
    omega: float            # rad/s: the fastest undamped natural frequency (0 without backlash or friction)
    rate: float             # pieces per second at least: PIECES_PER_PERIOD·ω/2π
    quantities: tuple       # (row of Q, sign s, offset c, strict): in the mode while s·(q − c) > 0 (≥ 0)
    stored: np.ndarray      # energy_stored = yᵀ·stored·y
    heat: np.ndarray | None  # heat_flow = yᵀ·heat·y (None: nothing dissipates in the mode)
    heat_sparse: object     # heat as a scipy.sparse CSR matrix (the bracket pieces' series; None with heat)
    passive: bool           # no force limit or damping bound acts: the heat flow is ≥ 0 in the mode


class ContactSystem(MemoryCore):
    """The modes of the nonlinear or lossy train and their propagators (the base of `ContactStepper`).

    Augmented state y = (e (ne), θ_r, ω_r, off (2), off' (2), off'' (2), off''' (2), f, τ (3), g0 (2), 1):
    e = (δ, v, φ) as in `MemoryStepper`, θ_r and ω_r the rigid coordinates (θ = u0 θ_r + W δ), off the
    transmission error, off' off'' its derivatives, off''' (held) its third derivative over the internal
    step, f = u0ᵀτ/m_r the rigid acceleration of the torques (to one rounding), g0 the contact deflection
    at t = 0 (where the kernel's slow part is measured from). The propagators are cached per (mode, level k,
    step size), with the 9-digit rounding rule of `MemoryStepper._propagator`, and with them (with a
    transmission error) the integrals of the heat flow over the pieces.
    """

    LADDERS = 64      # modes × step sizes whose propagators per level are kept (LRU)

    def __init__(self, train, *, tolerance: float, event_tolerance: float, steps_per_mesh_cycle: int, theta0,
                 omega0, quasi_static_tau) -> None:
        # the mesh's excitation, clearance and losses first: the quasi-static start of the base depends on them
        self.excitations = excitations(train)
        self.half_gap = np.array([train.backlash_1, train.backlash_2]) / 2
        self.two_sided = self.half_gap == 0.0
        # the damping bound acts on a mesh with backlash only (as ElastoBacklash's for b = 0)
        self.bound = [bool(getattr(train, f"damping_bound_{i + 1}")) and not self.two_sided[i] for i in range(2)]
        self.losses = Losses(train)
        # the sign of a two-sided lossy mesh's force changes where the force passes −side·SIGN_FLOOR·c: a tie
        # at F = 0 (a start from rest, where rounding gives the force a slope of either sign) does not chatter
        self._sign_floor = [SIGN_FLOOR * c for c in train.stiffnesses.tolist()]
        super().__init__(train, tolerance=tolerance, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self.event_tolerance = EVENT_TOLERANCE.check(event_tolerance)
        self.steps_per_mesh_cycle = STEPS_PER_MESH_CYCLE.check(steps_per_mesh_cycle)
        self._build_rows()
        self._build_bounds()
        self._maps = OrderedDict()     # (mode, rounded h) -> propagator rows per level (None: not yet needed)
        self._integrals = OrderedDict()  # (mode, rounded h) -> heat-flow integrals per level
        self._modes = {}               # mode -> _Mode
        self._rows = {}                # mode -> force rows
        self._output_maps = {}         # mode -> rows of the outputs
        self._bottom = 0               # the bracket level of the step under way

    # --- the system ------------------------------------------------------------------------
    def _build_rows(self):
        """The slots of y, the rows of the element forces, of the shaft speeds and of the event quantities."""
        tr, G = self.train, self.G
        c, ca = tr.stiffnesses, tr.c_alphas
        sizes = [len(k.rates) for k in self.kernels]
        ne = 4 + sum(sizes)
        self.ne, self.na = ne, ne + 17
        self.THR, self.OMR = ne, ne + 1
        self.OFF, self.RATE, self.CURV, self.JERK = ne + 2, ne + 4, ne + 6, ne + 8
        self.FA, self.TAU, self.G0 = ne + 10, ne + 11, ne + 14
        self.nprop = ne + 8             # propagated rows: e, θ_r, ω_r, off, off', off''
        self._aim_rows = [0, 1, 2, 3, self.THR, self.OMR]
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
        # the shaft speeds ω = u0 ω_r + W v and the unit rows
        self.unit = np.eye(self.na)
        self.Omega = np.zeros((3, self.na))
        self.Omega[:, self.OMR], self.Omega[:, 2:4] = self.rigid_mode, self.W
        # event quantities q = Q·y: d_1, d_2, F_el front/back of mesh 1, of mesh 2, the drivers' angles
        Q = np.zeros((8, self.na))
        Q[0:2, 0:2] = np.eye(2)
        Q[0:2, self.OFF:self.OFF + 2] = -np.eye(2)
        Q[2:6] = self.fel.reshape(4, self.na)
        for i, m in enumerate(self.excitations):
            Q[6 + i, 0:2], Q[6 + i, self.THR] = self.W[m.shaft], self.rigid_mode[m.shaft]
        # doubled[i][side]: 2·c·g of mesh i against that flank, the force of the bounded mode (unit factor);
        # with a damping bound the rows 8–11 of Q: F_el − 2·c·g = f_d − c·g, mesh 1 front/back, mesh 2
        self.doubled = np.zeros((2, 2, self.na))
        for i in range(2):
            for j, side in enumerate((1, -1)):
                row = self.doubled[i, j]
                row[i], row[self.OFF + i], row[-1] = 2.0 * c[i], -2.0 * c[i], -2.0 * c[i] * side * self.half_gap[i]
        if any(self.bound):
            Q = np.vstack((Q, (self.fel - self.doubled).reshape(4, self.na)))
        # per shaft with a Coulomb-type friction three rows: ω_k and its break-away rows (those per mode)
        self.SHAFT = len(Q)
        Q = np.vstack((Q, np.zeros((3 * len(self.losses.frictional), self.na))))
        for j, k in enumerate(self.losses.frictional):
            Q[self.SHAFT + 3 * j] = self.Omega[k]
        self.Q = Q
        self.nq = len(Q)                # event quantities; their rates are the rows nq.. of R

    def _force_rows(self, mode):
        """F = rows·y (2 × na) in `mode` (cached per mode)."""
        rows = self._rows.get(mode)
        if rows is None:
            rows = np.zeros((2, self.na))
            for i, (side, transmits, level) in enumerate(mode[:2]):
                if transmits:
                    rows[i] = self.excitations[i].factors[level] * (self.doubled if transmits == 2 else
                                                                    self.fel)[i, 0 if side > 0 else 1]
            self._rows[mode] = rows
        return rows

    def _output_rows(self, mode):
        """(θ_in, ω (3), δ (2), F (2)) = rows·y (8 × na) in `mode` (cached per mode): θ = u0 θ_r + W δ,
        ω = u0 ω_r + W v, the tooth forces of `_force_rows`."""
        rows = self._output_maps.get(mode)
        if rows is None:
            rows = np.zeros((8, self.na))
            rows[0, self.THR], rows[0, 0:2] = 1.0, self.W[0]
            rows[1:4, self.OMR], rows[1:4, 2:4] = self.rigid_mode, self.W
            rows[4, 0] = rows[5, 1] = 1.0
            rows[6:8] = self._force_rows(mode)
            self._output_maps[mode] = rows
        return rows

    def _force_signs(self, mode) -> list[int]:
        """The sign of each tooth force in `mode` (0: none transmitted)."""
        return [side if transmits else 0 for side, transmits, _ in mode[:2]]

    def _shaft_rows(self, mode):
        """(F, ideal): the force rows and the lossless torques τ − G·F on the shafts, as maps of y."""
        F = self._force_rows(mode)
        return F, self.unit[self.TAU:self.TAU + 3] - self.G @ F

    def _generator(self, mode):
        """d/dt y = A·y in `mode` (rows of the constant slots are 0)."""
        na = self.na
        A = np.zeros((na, na))
        A[0:2, 2:4] = np.eye(2)
        A[2:4] = -self.H @ self._force_rows(mode)
        A[2:4, self.TAU:self.TAU + 3] += self.MinvG.T
        for i, (side, _, _) in enumerate(mode[:2]):
            sl = self.phi[i]
            A[sl, sl] = -np.diag(self.kernels[i].rates)
            if side != 0:               # the element follows g' = v − off' while a flank touches
                A[sl, 2 + i], A[sl, self.RATE + i] = 1.0, -1.0
        A[self.THR, self.OMR] = 1.0     # θ_r' = ω_r, ω_r' = f (+ the losses' share)
        A[self.OMR, self.FA] = 1.0
        if self.losses.lossy:
            F, ideal = self._shaft_rows(mode)
            D = self.losses.torques(mode[2], self._force_signs(mode), F, self.Omega, ideal, self.unit[-1])
            A[2:4] += self.MinvG.T @ D
            if STUCK in mode[2]:        # ω_r' = u0ᵀ(net torques)/m_r: 0 to the bit with every shaft stuck
                A[self.OMR] = (self.rigid_mode @ (ideal + D)) / self.rigid_mass
            else:
                A[self.OMR] += (self.rigid_mode @ D) / self.rigid_mass
        A[self.OFF:self.OFF + 2, self.RATE:self.RATE + 2] = np.eye(2)
        A[self.RATE:self.RATE + 2, self.CURV:self.CURV + 2] = np.eye(2)
        A[self.CURV:self.CURV + 2, self.JERK:self.JERK + 2] = np.eye(2)
        return A

    def _event_rows(self, mode):
        """Q of `mode`: the shared rows with the break-away rows of the mode's force signs."""
        if not self.losses.frictional:
            return self.Q
        Q = self.Q.copy()
        F, ideal = self._shaft_rows(mode)
        signs = self._force_signs(mode)
        for j, k in enumerate(self.losses.frictional):
            Q[self.SHAFT + 3 * j + 1], Q[self.SHAFT + 3 * j + 2] = self.losses.breakaway(
                k, signs, F, self.Omega, ideal, self.unit[-1])
        return Q

    def _energy_forms(self, mode, A):
        """(stored, heat): the quadratic forms of energy_stored and heat_flow in `mode` (`solvers.energy`):
        kinetic energy, the elements (on their contact deflection, their kernel states following g' while a
        flank touches), the bearings and the gears' friction (−Δ_k·ω_k on each shaft not stuck), and where
        the force limit or the damping bound acts, (F − s·F_el)·g': the element's energy changes by s·F_el·g'
        less its dissipation while the shafts deliver F·g' (at α = 1 the spring's energy released into the
        dashpot as the flanks part, −c·g·g' ≥ 0)."""
        na, unit, tr = self.na, self.unit, self.train
        S, Qh = np.zeros((na, na)), np.zeros((na, na))
        add_kinetic(S, self.OMR, slice(2, 4), self.rigid_mass, self.W, self.mass)
        c, ca = tr.stiffnesses.tolist(), tr.c_alphas.tolist()
        for i, (side, transmits, level) in enumerate(mode[:2]):
            factor = self.excitations[i].factors[level]
            if side != 0:
                g = unit[i] - unit[self.OFF + i] - side * self.half_gap[i] * unit[-1]
                rate = unit[2 + i] - unit[self.RATE + i]
            else:
                g = rate = np.zeros(na)
            add_element(S, Qh, self.kernels[i], c[i], ca[i], g, rate, unit[self.G0 + i], self.phi[i], factor)
            j = 0 if side > 0 else 1
            if side != 0 and transmits != 1:
                add_symmetric(Qh, factor * ((self.doubled[i, j] if transmits == 2 else 0.0) - self.fel[i, j]), rate)
        if self.losses.lossy:
            F, ideal = self._shaft_rows(mode)
            D = self.losses.torques(mode[2], self._force_signs(mode), F, self.Omega, ideal, unit[-1])
            for k, state in enumerate(mode[2]):
                if state != STUCK:
                    add_symmetric(Qh, -D[k], self.Omega[k])
        return S, (Qh if np.any(Qh) else None)

    def _build_bounds(self):
        """What the pieces are cut by: ρ, an estimate of the spectral radius of every mode's generator (the
        fastest kernel rate, and |λ| ≤ (b + √(b² + 4ω²))/2 of the elastic train with every flank transmitting
        at the stiffer level, b the ∞-norm of its damping H·diag(s·cα·dashpot), plus the viscous bearings'),
        for the Taylor series of the bracket pieces; with backlash or a Coulomb-type friction the fewest
        pieces per second, PIECES_PER_PERIOD·ω/2π with ω the natural frequency of the train with every flank
        transmitting at the stiffer level (`_natural`), the fastest of any mode. A mesh with a damping bound
        counts with the stiffer of its element and of the bounded mode's 2·c."""
        self._H = self.H.tolist()
        self._u0 = self.rigid_mode.tolist()
        self._W = self.W.tolist()
        self._gaps = self.half_gap.tolist()
        self._sides = self.two_sided.tolist()
        ca = self.train.c_alphas.tolist()
        # the element's stiffness at high frequency, every kernel node a spring: c + cα·(spring + Σ w)
        self._stiff_hf = [c + a * (k.spring + sum(k.weights.tolist()))
                          for c, a, k in zip(self.train.stiffnesses.tolist(), ca, self.kernels)]
        self.backlash = not all(self._sides)
        self.friction = bool(self.losses.frictional)
        self.events_possible = self.backlash or self.friction or any(m.varies for m in self.excitations)
        top = [max(m.factors) for m in self.excitations]
        w = self._frequency([s * (max(k, 2.0 * c) if on else k) for s, k, c, on in
                             zip(top, self._stiff_hf, self.train.stiffnesses.tolist(), self.bound)])
        damping = [s * a * k.dashpot for s, a, k in zip(top, ca, self.kernels)]
        (h00, h01), (h10, h11) = self._H
        b = max(abs(h00 * damping[0]) + abs(h01 * damping[1]), abs(h10 * damping[0]) + abs(h11 * damping[1]))
        b += max(v / m for v, m in zip(self.losses.viscous, self.mass.tolist())) * 3.0
        self.rho = max([0.5 * (b + math.sqrt(b * b + 4.0 * w * w))] + [float(k.rates.max()) for k in self.kernels
                                                                      if len(k.rates)])
        doubled = {(a and self.bound[0], b and self.bound[1]) for a in (False, True) for b in (False, True)}
        self._worst_rate = (PIECES_PER_PERIOD * max(self._natural(top, d) for d in sorted(doubled)) / TWO_PI
                            if self.backlash or self.friction else 0.0)
        self._exponents = np.arange(MAX_TERMS + 1, dtype=float)
        nodes = np.arange(SAMPLES + 1) / SAMPLES
        m = self._exponents[:, None]
        # τ^m and d/dτ τ^m at the sample points (the values and rates of the series there)
        self._values_at = nodes[None, :] ** m
        self._rates_at = np.where(m > 0, m * nodes[None, :] ** np.maximum(m - 1, 0), 0.0)
        self._inverse_factorials = np.array([1.0 / math.factorial(k) for k in range(MAX_TERMS + 1)])

    def _frequency(self, k) -> float:
        """ω (rad/s): the fastest undamped natural frequency of the elastic train with mesh stiffnesses k
        (the largest eigenvalue of H·diag(k), in closed form)."""
        (h00, h01), (h10, h11) = self._H
        a, d = h00 * k[0], h11 * k[1]
        half = 0.5 * (a - d)
        lam = 0.5 * (a + d) + math.sqrt(half * half + (h01 * k[1]) * (h10 * k[0]))
        return math.sqrt(lam) if lam > 0.0 else 0.0

    def _natural(self, factors, doubled=(False, False)) -> float:
        """ω (rad/s) of the elastic train whose meshes have the stiffness factors s (0: not transmitting),
        each element with its storage stiffness at ω, c + cα·(spring + Σ w ω²/(ω² + z²)): four fixed-point
        steps from the static stiffness c + cα·spring; a mesh in the bounded mode (`doubled`) 2·c."""
        ca = self.train.c_alphas.tolist()
        c = self.train.stiffnesses.tolist()
        w = self._frequency([s * (2.0 * c[i]) if doubled[i] else s * (c[i] + ca[i] * k.spring)
                             for i, (s, k) in enumerate(zip(factors, self.kernels))])
        for _ in range(4):
            w2 = w * w
            w = self._frequency([s * (2.0 * c[i]) if doubled[i] else
                                 s * (c[i] + ca[i] * (k.spring + sum(a * w2 / (w2 + z * z) for a, z in
                                                                     zip(k.weights.tolist(), k.rates.tolist()))))
                                 for i, (s, k) in enumerate(zip(factors, self.kernels))])
        return w

    def _mode_data(self, mode) -> _Mode:
        """The generator, event rows, natural frequency, event quantities and energy forms of `mode` (cached)."""
        data = self._modes.get(mode)
        if data is None:
            A = self._generator(mode)
            omega = self._natural([self.excitations[i].factors[level] if transmits else 0.0
                                   for i, (_, transmits, level) in enumerate(mode[:2])],
                                  [transmits == 2 for _, transmits, _ in mode[:2]]) \
                if self.backlash or self.friction else 0.0
            quantities = [q for i, (side, transmits, _) in enumerate(mode[:2]) if not self._sides[i]
                          for q in mesh_quantities(i, side, transmits, self._gaps[i], self.bound[i])]
            quantities += [(2 + 2 * i, float(mode[i][0]), -mode[i][0] * self._sign_floor[i], False) for i in range(2)
                           if self._sides[i] and self.losses.signed[i]]     # the force keeps its sign
            for j, k in enumerate(self.losses.frictional):
                row, state = self.SHAFT + 3 * j, mode[2][k]
                quantities += ([(row + 1, -1.0, 0.0, False), (row + 2, -1.0, 0.0, False)] if state == STUCK
                               else [(row, float(state), 0.0, True)])
            Q = self._event_rows(mode)
            stored, heat = self._energy_forms(mode, A)
            data = self._modes[mode] = _Mode(A, scipy.sparse.csr_matrix(A), Q, np.vstack((Q, Q @ A)), omega,
                                             PIECES_PER_PERIOD * omega / TWO_PI, tuple(quantities), stored, heat,
                                             None if heat is None else scipy.sparse.csr_matrix(heat),
                                             all(side == 0 or transmits == 1 for side, transmits, _ in mode[:2]))
        return data

    def _levels_of(self, cache: OrderedDict, mk) -> list:
        """The list per level (None: not yet needed) of (mode, key) in an LRU cache of LADDERS entries."""
        levels = cache.get(mk)
        if levels is None:
            levels = cache[mk] = [None] * (MAX_LEVEL + 1)
            if len(cache) > self.LADDERS:
                cache.popitem(last=False)
        else:
            cache.move_to_end(mk)
        return levels

    def _ladder(self, mode, key, level):
        """Rows of y ↦ y(t + key/2^level) for e, θ_r, ω_r, off, off' and off'' in `mode`, kept per (mode, key)
        for the levels in use (LRU): at the bracket level and deeper (ρ·length ≤ 1) the Taylor series of the
        generator (`_exponential`), above it each level squared up from the one below it, down to the
        bracket level; with no events possible a level too long for the series has scipy's expm."""
        levels = self._levels_of(self._maps, (mode, key))
        E = levels[level]
        if E is None:
            data, bottom, n = self._mode_data(mode), self._bottom, self.nprop
            length = math.ldexp(key, -level)
            if self.rho * length <= BRACKET_REACH:
                E = levels[level] = self._exponential(data, length)
            elif level >= bottom:
                E = levels[level] = expm(data.A * length)[:n]
            else:
                k = next((j for j in range(level + 1, bottom + 1) if levels[j] is not None), bottom)
                if levels[k] is None:
                    levels[k] = self._exponential(data, math.ldexp(key, -k))
                with one_blas_thread():
                    for j in range(k - 1, level - 1, -1):
                        F = levels[j + 1]          # the rows of [[F], [0, I]]²
                        S = F[:, :n] @ F
                        S[:, n:] += F[:, n:]
                        levels[j] = S
                E = levels[level]
        return E

    def _full(self, E):
        """The propagator rows E completed by the identity rows of the held slots (na × na)."""
        P = self.unit.copy()
        P[:self.nprop] = E
        return P

    def _integral(self, mode, key, level):
        """X with y₀ᵀ X y₀ = ∫ heat flow over a piece of key/2^level from y₀ in `mode`, kept per (mode, key)
        and level as the ladder: at the bracket level and deeper the Taylor series of ∫ e^{Aᵀt} H e^{At} dt,
        above it X(2L) = X(L) + E(L)ᵀ X(L) E(L) from the level below (with no events possible, from the level
        of the series with its propagator squared up)."""
        levels = self._levels_of(self._integrals, (mode, key))
        X = levels[level]
        if X is None:
            data, bottom = self._mode_data(mode), self._bottom
            length = math.ldexp(key, -level)
            if self.rho * length <= BRACKET_REACH:
                X = levels[level] = self._heat_series(data, length)
            elif level >= bottom:
                # no events possible (no bracket level): from the level of the series, doubled up with the
                # series' propagator squared (Van Loan's block exponential would hold e^{z·length} of the
                # fastest kernel rate, e^135 at 10 µs)
                k = self._levels(key, self.rho / BRACKET_REACH)
                X = self._heat_series(data, math.ldexp(key, -k))
                P = self._full(self._exponential(data, math.ldexp(key, -k)))
                with one_blas_thread():
                    for _ in range(k - level):
                        X = X + P.T @ X @ P
                        P = P @ P
                levels[level] = X
            else:
                k = next((j for j in range(level + 1, bottom + 1) if levels[j] is not None), bottom)
                if levels[k] is None:
                    levels[k] = self._heat_series(data, math.ldexp(key, -k))
                with one_blas_thread():
                    for j in range(k - 1, level - 1, -1):
                        P = self._full(self._ladder(mode, key, j + 1))
                        levels[j] = levels[j + 1] + P.T @ levels[j + 1] @ P
                X = levels[level]
        return X

    def _heat_series(self, data, length):
        """∫₀^length e^{Aᵀt} H e^{At} dt = length·Σ_m T_m/(m + 1), T_0 = H, T_{m+1} = length/(m + 1)·(AᵀT_m +
        T_m A) (T_m = Y_m length^m/m! with Y_m the m-th derivative of e^{Aᵀt} H e^{At} at 0; its terms shrink
        as (2ρ·length)^m/m!)."""
        AL = data.sparse
        T = data.heat.copy()
        X = T.copy()
        for m in range(1, taylor_terms(2.0 * self.rho * length) + 2):
            AT = (AL.T @ T).T       # (Aᵀ T)ᵀ = T A for symmetric T
            T = (AT.T + AT) * (length / m)
            X += T / (m + 1)
        return X * length

    def _exponential(self, data, length):
        """Rows [:nprop] of exp(A·length) for ρ·length ≤ 1: the Taylor series of `taylor_terms` terms in
        Horner's form, S = I + (A·length/m)·S from the last term down (A sparse: O(na²) per term)."""
        AL = data.sparse * length
        S = np.eye(self.na)
        diagonal = np.arange(self.na)
        for m in range(taylor_terms(self.rho * length), 0, -1):
            S = AL @ S
            S /= m
            S[diagonal, diagonal] += 1.0
        return S[:self.nprop]

    def _series(self, A, y, length):
        """K (terms + 1, na): y(t + τ·length) = Σ_m K[m] τ^m, K[m] = (length^m/m!) A^m y (Taylor series, terms
        from ρ·length)."""
        terms = taylor_terms(self.rho * length)
        K = np.empty((terms + 1, self.na))
        K[0] = y
        AL = A * length
        for m in range(1, terms + 1):      # (A·length)^m y, then over m!
            np.dot(AL, K[m - 1], out=K[m])
        K *= self._inverse_factorials[:terms + 1, None]
        return K

    def _series_heat(self, data, K, rest, root) -> float:
        """∫ heat flow over the first `root` (of 1) of a series K over `rest` (s): Σ_mn (K H Kᵀ)_mn·rest·
        root^(m+n+1)/(m+n+1), with H sparse (the kernel states' diagonal, the rows of g' and of the speeds, the
        force rows where a limit acts: the dense H·Kᵀ would be na² per term)."""
        if data.heat is None:
            return 0.0
        P = K @ (data.heat_sparse @ K.T)
        m = np.arange(K.shape[0])
        s = m[:, None] + m[None, :] + 1.0
        out = float(rest * np.sum(P * (root ** s / s)))
        return max(out, 0.0) if data.passive else out      # ≥ 0 exactly: a negative value is rounding
