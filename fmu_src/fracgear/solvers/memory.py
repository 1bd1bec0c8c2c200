"""The memory solver: exact stepping of the sum-of-exponentials system of the linear mesh."""
from __future__ import annotations

import math
from collections import OrderedDict
from fractions import Fraction

import numpy as np

from .base import HUGE, Stepper, mesh_values
from .kernels import soe_kernel
from .linalg import expm
from .settings import TOLERANCE

_SPLIT = 134217729.0   # 2**27 + 1: Veltkamp's constant, splits a double into two 26-bit halves


class MemoryCore(Stepper):
    """What the memory solvers of the linear and of the nonlinear mesh share: the sum-of-exponentials
    kernels of both tooth elements, the split into the rigid mode and the elastic subsystem (masses,
    W, u0, m_r) and the rigid acceleration to one rounding. A state is tied to the tolerance (the
    kernel nodes depend on it)."""

    FASTEST_FLOOR = 1e5   # rad/s: kernel accurate for responses down to ~1/(27·1e5) s (steps ≥ 1 µs)

    def __init__(self, train, *, tolerance: float = TOLERANCE.default, theta0=(0, 0, 0), omega0=(0, 0, 0),
                 quasi_static_tau=None) -> None:
        super().__init__(train, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self._build_kernels(tolerance)
        self._build_geometry()
        self._tau: list[float] | None = None   # torques of the last step (as a list)
        self._huge_load = self._huge_state = False   # magnitudes that can overflow (see MemoryStepper._advance)

    def _build_kernels(self, tolerance: float) -> None:
        self.tolerance = TOLERANCE.check(tolerance)
        # the kernel must be right from the highest natural frequency and from the shortest step on:
        # a load step is answered at t = h, 2h, …, where a slow train still sees D^α at ~1/h
        fastest = max(math.sqrt(self.train.modal_omega2[-1]), self.FASTEST_FLOOR)
        self.kernels = [soe_kernel(a, self.tolerance, fastest=fastest) for a in self.train.alphas]

    def _build_geometry(self) -> None:
        """Masses, W, the rigid mode and its mass, u0 as double-doubles (the rigid acceleration)."""
        G = self.G
        self.mass = np.diag(self.train.mass_matrix).copy()
        self.MinvG = G / self.mass[:, None]
        self.W = self.MinvG @ np.linalg.inv(G.T @ self.MinvG)
        self.rigid_mode = self.train.rigid_mode
        self.rigid_mass = float(self.rigid_mode @ (self.mass * self.rigid_mode))
        # u0[1], u0[2] as exact ratios of the base radii, split into double-double (hi, lo)
        r = [Fraction(x) for x in self.r]
        ratios = (r[0] / r[1], r[0] * r[2] / (r[1] * r[3]))
        self._u0_dd = tuple((float(q), float(q - Fraction(float(q)))) for q in ratios)

    def _rigid_acceleration(self, t0: float, t1: float, t2: float) -> float:
        """f = u0ᵀτ / m_r (rad/s²) with u0ᵀτ to within one rounding of its exact value.

        For (nearly) balanced torques u0ᵀτ cancels: a plain dot product would leave an error of
        ~1e-16·|τ|, a spurious rigid acceleration whose angle grows like t² (1e-10 rad after
        10 s). The products use Dekker's error-free split and the sum math.fsum.
        """
        (a1, b1), (a2, b2) = self._u0_dd
        if max(abs(t1), abs(t2)) >= 1e300:   # the split would overflow; such torques overflow anyway
            return (t0 + a1 * t1 + a2 * t2) / self.rigid_mass
        terms = [t0, b1 * t1, b2 * t2]
        for a, t in ((a1, t1), (a2, t2)):
            p = a * t
            c = _SPLIT * a
            ah = c - (c - a)
            c = _SPLIT * t
            th = c - (c - t)
            terms += (p, ((ah * th - p) + ah * (t - th) + (a - ah) * th) + (a - ah) * (t - th))
        return math.fsum(terms) / self.rigid_mass

    def _signature(self) -> dict:
        # the kernel nodes depend on the tolerance: a state of another tolerance is incompatible
        return {**super()._signature(), "tolerance": self.tolerance}


class MemoryStepper(MemoryCore):
    """Exact stepping of the sum-of-exponentials system; cost per step independent of history.

    The motion splits into the rigid mode u0 (Gᵀu0 = 0, u0[0] = 1) and the elastic subsystem
    e = (δ (2), v = Gᵀω (2), φ_1, φ_2):
        δ' = v,   v' = Gᵀ M⁻¹ (τ − G F),   φ_ij' = −z_ij φ_ij + v_i,
        F_i = c_i δ_i + cα_i (spring_i (δ_i − δ0_i) + dashpot_i v_i + Σ_j w_ij φ_ij),
    and the rigid coordinate: θ_r' = ω_r, ω_r' = u0ᵀτ / m_r with m_r = u0ᵀ M u0. The train is
    θ = u0 θ_r + W δ, ω = u0 ω_r + W v with W = M⁻¹G (GᵀM⁻¹G)⁻¹ (GᵀW = I, u0ᵀ M W = 0).
    The rigid speed never enters the elastic equations, so a rigid spin cannot reach δ, F or the
    kernel states, and δ never comes from a difference of large angles. With τ held, the elastic
    state advances exactly (e ↦ P(h)·(e, τ, δ0), one matrix exponential per step size) and the
    rigid one in closed form; the outputs are a fixed linear map of the new state.
    """

    solver = "memory"
    CACHE_SIZE = 16   # propagators per exact step size, and matrix exponentials per 9-digit key, kept (LRU)

    def __init__(self, train, *, tolerance: float = TOLERANCE.default, theta0=(0, 0, 0), omega0=(0, 0, 0),
                 quasi_static_tau=None) -> None:
        super().__init__(train, tolerance=tolerance, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self._build_system()
        ne = self.ne
        # s = (e (ne), θ_r, ω_r, f, τ (3), δ0 (2)), f = u0ᵀτ/m_r the rigid acceleration (rad/s²);
        # both buffers carry δ0, f and τ are written at each step
        self.s = np.zeros(ne + 8)
        self.s[0:2] = self.delta_initial
        self.s[2:4] = mesh_values(self.G, self.omega_initial)
        self.s[ne] = self.theta_in_initial - self.W[0] @ self.delta_initial
        self.s[ne + 1] = self.rigid_mode @ (self.mass * self.omega_initial) / self.rigid_mass
        self.s[ne + 6:] = self.delta_initial
        self._snew = self.s.copy()
        self._h = None                  # step size of the propagator in use (hot path of _advance)
        self._cache = OrderedDict()     # exact h -> P(h)
        self._expm_cache = OrderedDict()  # rounded h -> (expm rows, their h-derivative)
        # relaxed element: at t = 0 nothing has built up, not even in the fast (dashpot) part
        self._set_outputs(self.theta_in_initial, self.omega_initial, self.delta_initial,
                          train.stiffnesses * self.delta_initial)

    def _build_system(self):
        """Aug (d/dt (e, τ, δ0), zero rows for τ, δ0) and the output map L: outputs = L·s."""
        tr, G, MinvG = self.train, self.G, self.MinvG
        c, ca = tr.stiffnesses, tr.c_alphas
        sizes = [len(k.rates) for k in self.kernels]
        ne = 4 + sum(sizes)
        na = ne + 5                     # (e, τ, δ0)
        fmap = np.zeros((2, na))        # F = fmap·(e, τ, δ0)
        aug = np.zeros((na, na))
        aug[0:2, 2:4] = np.eye(2)
        start = 4
        for i, (k, size) in enumerate(zip(self.kernels, sizes)):
            sl = slice(start, start + size)
            fmap[i, i] = c[i] + ca[i] * k.spring
            fmap[i, ne + 3 + i] = -ca[i] * k.spring
            fmap[i, 2 + i] = ca[i] * k.dashpot
            fmap[i, sl] = ca[i] * k.weights
            aug[sl, sl] = -np.diag(k.rates)
            aug[sl, 2 + i] = 1.0
            start += size
        aug[2:4, :] = -(G.T @ MinvG) @ fmap
        aug[2:4, ne:ne + 3] = MinvG.T
        # outputs from s = (e, θ_r, ω_r, f, τ, δ0): θ = u0 θ_r + W δ, ω = u0 ω_r + W v, δ, F
        L = np.zeros((10, ne + 8))
        L[0:3, ne], L[0:3, 0:2] = self.rigid_mode, self.W
        L[3:6, ne + 1], L[3:6, 2:4] = self.rigid_mode, self.W
        L[6:8, 0:2] = np.eye(2)
        L[8:10, :ne] = fmap[:, :ne]
        L[8:10, ne + 6:] = fmap[:, ne + 3:]
        self.ne, self.aug, self.L = ne, aug, L

    def _elastic_maps(self, key):
        """expm(Aug·key)[:ne] and its derivative in h, Aug[:ne]·expm(Aug·key), cached per key."""
        maps = self._expm_cache.get(key)
        if maps is None:
            E = expm(self.aug * key)
            maps = (E[:self.ne], self.aug[:self.ne] @ E)
            self._expm_cache[key] = maps
            if len(self._expm_cache) > self.CACHE_SIZE:
                self._expm_cache.popitem(last=False)
        else:
            self._expm_cache.move_to_end(key)
        return maps

    def _propagator(self, h):
        """P(h): s = (e, θ_r, ω_r, f, τ, δ0) ↦ new (e, θ_r, ω_r), cached per exact h (LRU).

        Elastic rows: the matrix exponential is computed for key = h rounded to 9 significant
        digits and corrected to first order, P(key) + (h − key)·dP/dh(key) (error ~(h − key)²,
        |h − key| ≤ 5e-10 h). Importers compute communication steps as differences of time
        points, which vary in the last bits: those steps share one expm, and the result is
        continuous in h and depends on h alone (bit-identical replays). Rigid rows: closed form.
        """
        P = self._cache.get(h)
        if P is not None:
            self._cache.move_to_end(h)
            return P
        ne = self.ne
        key = float(f"{h:.9g}")
        E, dE = self._elastic_maps(key)
        if h != key:
            E = E + (h - key) * dE
        P = np.zeros((ne + 2, ne + 8))
        P[:ne, :ne], P[:ne, ne + 3:] = E[:, :ne], E[:, ne:]
        P[ne, ne], P[ne, ne + 1], P[ne, ne + 2] = 1.0, h, 0.5 * h * h   # θ_r += h ω_r + h²/2 f
        P[ne + 1, ne + 1], P[ne + 1, ne + 2] = 1.0, h                    # ω_r += h f
        self._cache[h] = P
        if len(self._cache) > self.CACHE_SIZE:
            self._cache.popitem(last=False)
        return P

    def _advance(self, h, tau):
        # hot path: two matrix-vector products into preallocated buffers; the propagator of the
        # last step size is kept at hand (no cache lookup while h stays the same)
        if h != self._h:
            self._P = self._propagator(h)
            self._h = h
        s, snew, ne = self.s, self._snew, self.ne
        t = tau.tolist()
        if t != self._tau:              # new torques: into the (f, τ) slots of both buffers
            self._tau = t
            s[ne + 2:ne + 6] = snew[ne + 2:ne + 6] = [self._rigid_acceleration(*t)] + t
            self._huge_load = not sum(map(abs, t)) < HUGE
        if self._huge_load or self._huge_state:
            # expected overflow: torques (or a state left by them) near the float range, as the
            # reliability tests feed on purpose; the step then yields inf/nan outputs, which the
            # caller sees (the FMUs reject such a step and keep their state)
            with np.errstate(over="ignore", invalid="ignore"):
                np.dot(self._P, s, out=snew[:ne + 2])
                np.dot(self.L, snew, out=self.outputs)
                self._huge_state = not np.abs(self.outputs).max() < HUGE
        else:
            np.dot(self._P, s, out=snew[:ne + 2])
            np.dot(self.L, snew, out=self.outputs)
        self.s, self._snew = snew, s

    def _memory(self):
        ne = self.ne
        return {"s": self.s[:ne + 2], "delta0": self.s[ne + 6:]}

    def _restore(self, m):
        ne = self.ne
        self.s[:ne + 2] = m["s"]
        self.s[ne + 6:] = self._snew[ne + 6:] = m["delta0"]
        self._huge_state = True         # unknown magnitude: the next step checks it

