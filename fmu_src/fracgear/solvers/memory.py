"""The memory solver: exact stepping of the sum-of-exponentials system of the linear mesh."""
from __future__ import annotations

import cmath
import math
from collections import OrderedDict
from fractions import Fraction

import numpy as np
import scipy.linalg

from .base import HUGE, Stepper, mesh_values
from .energy import add_element, add_kinetic, dissipates
from .kernels import soe_kernel
from .linalg import expm
from .settings import TOLERANCE

_SPLIT = 134217729.0   # 2**27 + 1: Veltkamp's constant, splits a double into two 26-bit halves


CLUSTER = 1e-8   # eigenvalues closer than this (relative) are one cluster for the Newton step


def _newton_step(Ab, lam, Vb):
    """One Newton step on an eigendecomposition Ab Vb = Vb Λ: with E = Vb⁻¹(Ab Vb − Vb Λ), λ_k += E_kk
    and v_k += Σ_i v_i E_ik / (λ_k − λ_i) where |E_ik| < 1e-3 |λ_k − λ_i| and the two eigenvalues are
    not a cluster (|λ_k − λ_i| > CLUSTER·max(|λ_k|, |λ_i|): equal kernels on both meshes give equal
    rates, whose vectors are any basis of their space and which one step would make merely close);
    real eigenvalues stay real, each pair (λ, conj λ) side by side stays conjugate, the vectors unit-norm."""
    real = lam.imag == 0.0
    E = np.linalg.solve(Vb, Ab @ Vb - Vb * lam)
    gap = lam[None, :] - lam[:, None]                       # gap[i, k] = λ_k − λ_i
    size = np.abs(lam)
    ok = (np.abs(E) < 1e-3 * np.abs(gap)) & (np.abs(gap) > CLUSTER * np.maximum(size[None, :], size[:, None]))
    np.fill_diagonal(ok, False)
    lam = lam + np.diag(E)
    Vb = Vb + Vb @ np.where(ok, E / np.where(ok, gap, 1.0), 0.0)
    lam[real], Vb[:, real] = lam[real].real, Vb[:, real].real
    first = np.flatnonzero(lam.imag > 0.0)
    first = first[(first + 1 < len(lam))]
    lam[first + 1], Vb[:, first + 1] = lam[first].conj(), Vb[:, first].conj()
    return lam, Vb / np.linalg.norm(Vb, axis=0)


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
        # the work of the held torques (energy_dissipated by the balance): committed over the runs of equal
        # torques before the current one, which holds _work_tau since the angles _work_theta
        self._work, self._work_tau, self._work_theta = 0.0, None, None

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

    def _commit_work(self, theta, t):
        """Close the run of equal torques at the angles theta (list of 3) and start one of torques t (only for
        torques that differ: a restored state continues its run, to the bit)."""
        if self._work_tau is not None:
            (a0, a1, a2), (b0, b1, b2) = self._work_tau, self._work_theta
            self._work += a0 * (theta[0] - b0) + a1 * (theta[1] - b1) + a2 * (theta[2] - b2)
        self._work_tau, self._work_theta = t, theta

    def _work_done(self, theta) -> float:
        """Work (J) of the held torques from t = 0 to the angles theta."""
        if self._work_tau is None:
            return 0.0
        (a0, a1, a2), (b0, b1, b2) = self._work_tau, self._work_theta
        return self._work + a0 * (theta[0] - b0) + a1 * (theta[1] - b1) + a2 * (theta[2] - b2)

    def _work_state(self) -> list[float]:
        """The work account as 7 floats (committed work, torques and angles of the run under way; NaN: none)."""
        return [self._work, *(self._work_tau or (math.nan,) * 3), *(self._work_theta or (math.nan,) * 3)]

    def _set_work_state(self, v) -> None:
        """The work account from the 7 floats of `_work_state` (an FMU state or a refused step's copy)."""
        v = [float(x) for x in v]
        self._work = v[0]
        self._work_tau, self._work_theta = (None, None) if math.isnan(v[1]) else (v[1:4], v[4:7])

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
    """Exact stepping of the sum-of-exponentials system; cost per step independent of history and of
    the step size.

    The motion splits into the rigid mode u0 (Gᵀu0 = 0, u0[0] = 1) and the elastic subsystem
    e = (δ (2), v = Gᵀω (2), φ_1, φ_2):
        δ' = v,   v' = Gᵀ M⁻¹ (τ − G F),   φ_ij' = −z_ij φ_ij + v_i,
        F_i = c_i δ_i + cα_i (spring_i (δ_i − δ0_i) + dashpot_i v_i + Σ_j w_ij φ_ij),
    and the rigid coordinate: θ_r' = ω_r, ω_r' = u0ᵀτ / m_r with m_r = u0ᵀ M u0. The train is
    θ = u0 θ_r + W δ, ω = u0 ω_r + W v with W = M⁻¹G (GᵀM⁻¹G)⁻¹ (GᵀW = I, u0ᵀ M W = 0).
    The rigid speed never enters the elastic equations, so a rigid spin cannot reach δ, F or the
    kernel states, and δ never comes from a difference of large angles.

    e' = A e + B u with u = (τ, δ0) held over a step. A is diagonalised once: A = V Λ V⁻¹, from the
    eigenvectors of the balanced matrix D⁻¹AD (`scipy.linalg.matrix_balance`; their condition
    number `modal_condition` is ~3 for Table 1 against ~2e5 unbalanced), and the state is kept in
    modal coordinates z = V⁻¹e, which advance exactly and elementwise for any step size h:
        z ↦ e^{λh} z + expm1(λh) Λ⁻¹V⁻¹B u   (the input held over the step),
    O(n) per step and no matrix exponential for a new h. The outputs are Re(LV z) plus the rigid and
    δ0 columns of the output map. Where the balanced eigenvectors are ill-conditioned (a mode
    near critical damping, `MODAL_CONDITION_LIMIT`), the stepper uses the matrix exponential
    of the augmented system instead (one per step size, cached), which needs no eigenvectors.
    """

    solver = "memory"
    CACHE_SIZE = 16   # step sizes whose matrix-exponential propagators are kept (oldest dropped)
    MODAL_CACHE_SIZE = 64   # step sizes whose modal factors are kept (all dropped when full; ~3 kB each)
    MODAL_CONDITION_LIMIT = 1e6   # balanced eigenvector condition number beyond which the modal form is not used

    def __init__(self, train, *, tolerance: float = TOLERANCE.default, theta0=(0, 0, 0), omega0=(0, 0, 0),
                 quasi_static_tau=None) -> None:
        super().__init__(train, tolerance=tolerance, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self._build_system()
        ne = self.ne
        # s = (e (ne), θ_r, ω_r, f, τ (3), δ0 (2)), f = u0ᵀτ/m_r the rigid acceleration (rad/s²)
        self.s = np.zeros(ne + 8)
        self.s[0:2] = self.delta_initial
        self.s[2:4] = mesh_values(self.G, self.omega_initial)
        self.s[ne] = self.theta_in_initial - self.W[0] @ self.delta_initial
        self.s[ne + 1] = self.rigid_mode @ (self.mass * self.omega_initial) / self.rigid_mass
        self.s[ne + 6:] = self.delta_initial
        self._h = None                  # step size of the propagator at hand (hot path of _advance)
        self._build_modes()
        if self.modal:
            # bw = (z: one z of each complex pair, then the real modes' z with imaginary part 0, as (re, im)
            # floats; θ_r, ω_r, 1): the step is two complex elementwise operations on z, and the outputs
            # are LR · bw, one product straight into the outputs
            self.bw = np.zeros(2 * self._nz + 3)
            self._z = self.bw[:2 * self._nz].view(complex)
            self._rigid_at = i = 2 * self._nz        # bw[i] = θ_r, bw[i + 1] = ω_r
            self.bw[self._compact[:ne]] = self.Winv @ self.s[:ne]
            self.bw[-1] = 1.0
            self._theta_r, self._omega_r = float(self.s[ne]), float(self.s[ne + 1])   # the rigid state, floats
            self.bw[i:i + 2] = self._theta_r, self._omega_r
            self._modal_cache = {}      # exact h -> (e^{λh}, expm1(λh)) of the real modes and of the pairs
            self._known = self._modal_cache
        else:
            self._cache = OrderedDict()     # exact h -> propagator (oldest first)
            self._snew = self.s.copy()
            self._expm_cache = OrderedDict()  # rounded h -> (expm rows, their h-derivative)
            self._known = self._cache
        # relaxed element: at t = 0 nothing has built up, not even in the fast (dashpot) part
        self._set_outputs(self.theta_in_initial, self.omega_initial, self.delta_initial,
                          train.stiffnesses * self.delta_initial)
        self._build_energy()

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

    def _build_energy(self):
        """The energy forms on x = (e, ω_r, δ0) (`solvers.energy`) and the work account: the train is
        lossless but for its elements, so energy_dissipated = work of the held torques − (stored −
        stored at t = 0), exact for the exact steps; the work is kept per run of equal torques (the
        committed part, and the torques and angles at the start of the run)."""
        ne = self.ne
        S, Q = np.zeros((ne + 3, ne + 3)), np.zeros((ne + 3, ne + 3))
        unit = np.eye(ne + 3)
        c, ca = self.train.stiffnesses.tolist(), self.train.c_alphas.tolist()
        start = 4
        for i, k in enumerate(self.kernels):
            phi = slice(start, start + len(k.rates))
            add_element(S, Q, k, c[i], ca[i], unit[i], unit[2 + i], unit[ne + 1 + i], phi)
            start = phi.stop
        add_kinetic(S, ne, slice(2, 4), self.rigid_mass, self.W, self.mass)
        self._S_energy, self._Q_heat = S, Q
        # the forms as their diagonal plus the few coordinates they couple (δ, v, ω_r, δ0: the kernel states
        # only enter squared), for the rows of `run`
        off = (S - np.diag(np.diag(S))) != 0.0
        off |= (Q - np.diag(np.diag(Q))) != 0.0
        self._coupled = np.flatnonzero(off.any(axis=0))
        k = np.ix_(self._coupled, self._coupled)
        self._S_diagonal, self._Q_diagonal = np.diag(S).copy(), np.diag(Q).copy()
        self._S_diagonal[self._coupled] = self._Q_diagonal[self._coupled] = 0.0
        self._S_coupled, self._Q_coupled = S[k], Q[k]
        self._dissipative = dissipates(self.kernels, ca)
        if self.modal:
            self._energy_maps()
        self._stored0 = self._forms()[0]

    @property
    def b(self) -> np.ndarray:
        """The modal state (w, θ_r, ω_r, 1): w = each complex pair's z as (re, im), then the real modes' z."""
        return self.bw[self._compact]

    def _energy_maps(self):
        """[S; Q] on the modal buffer b (x = R·b: e = Vr·w, ω_r, δ0 from the slot of 1), so that the energy
        outputs take one product (the modal form; δ0 enters, so again after a restore)."""
        ne = self.ne
        R = np.zeros((ne + 3, ne + 3))
        R[:ne, :ne], R[ne, ne + 1], R[ne + 1:, ne + 2] = self._Vr, 1.0, self.s[ne + 6:]
        self._energy_b = np.vstack((R.T @ self._S_energy @ R, R.T @ self._Q_heat @ R))

    def _forms(self) -> tuple[float, float]:
        """(energy stored, heat flow) of the state now."""
        if self.modal:
            b = self.b
            stored, heat = ((self._energy_b @ b).reshape(2, -1) @ b).tolist()
            return stored, heat
        ne = self.ne
        x = np.concatenate((self.s[:ne], self.s[ne + 1:ne + 2], self.s[ne + 6:]))
        return float(x @ self._S_energy @ x), float(x @ self._Q_heat @ x)

    def energy(self) -> list[float]:
        # inf/nan for states near the float range (a quadratic form: from |state| ~ 1e150 on), without a warning
        with np.errstate(over="ignore", invalid="ignore"):
            stored, heat = self._forms()
            if not self._dissipative:
                return [0.0, 0.0, stored]
            return [heat, self._work_done(self.theta.tolist()) - (stored - self._stored0), stored]

    def _build_modes(self):
        """The modal form of the elastic generator, if its balanced eigenvectors are well conditioned."""
        ne = self.ne
        A = self.aug[:ne, :ne]
        if not np.all(np.isfinite(A)):   # a parameter set beyond the float range: the checks of the start refuse it
            self.modal, self.modal_condition = False, math.inf
            return
        Ab, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
        lam, Vb = np.linalg.eig(Ab)
        Vb = Vb / np.linalg.norm(Vb, axis=0)
        for _ in range(2):   # the QR iteration leaves ~eps |Ab| in the slow modes (|λ| ~ 1e-13 |Ab|)
            lam, Vb = _newton_step(Ab, lam, Vb)
        self.modal_condition = float(np.linalg.cond(Vb, 1))   # 1-norm: the native FMU computes the same
        order = np.argsort(lam.imag != 0.0, kind="stable")       # the real eigenvalues first
        lam, Vb = lam[order], Vb[:, order]
        nr = int(np.count_nonzero(lam.imag == 0.0))
        # LAPACK gives each complex pair as (λ, conj λ) side by side; the step relies on it
        paired = np.array_equal(lam[nr + 1::2], lam[nr::2].conj())
        self.modal = bool(self.modal_condition <= self.MODAL_CONDITION_LIMIT and np.all(lam != 0) and paired)
        if not self.modal:
            return
        self._rates = lam[:nr].real.copy()
        self._pairs = lam[nr::2].tolist()
        V = Vb * scale[:, None]                                # V = D Vb
        # the real basis of the modal coordinates: e = Σ_pairs 2 Re(v_k z_k) + Σ_real v_j z_j = Vr·w with
        # w = (x_k, y_k of each pair's z_k = x_k + i y_k, then the real modes' z_j): inverted in real
        # arithmetic, so the real modes' coordinates are real by construction (a complex V⁻¹ leaves
        # imaginary parts of ~eps·condition there, which near critical damping reach 1e-9 of the outputs)
        npr = len(self._pairs)
        Vr = np.empty((ne, ne))
        Vr[:, 0:2 * npr:2], Vr[:, 1:2 * npr:2] = 2.0 * V[:, nr::2].real, -2.0 * V[:, nr::2].imag
        Vr[:, 2 * npr:] = V[:, :nr].real
        self._Vr = Vr
        self.Winv = np.linalg.inv(Vr)
        # Λ⁻¹V⁻¹B, the inputs (τ, δ0) in modal coordinates over λ: real for the real modes, complex for
        # the pairs; a step's forcing is expm1(λh)·Λ⁻¹V⁻¹B u
        WB = self.Winv @ self.aug[:ne, ne:]
        # the modal buffer bw holds z (pairs, then real modes) as (re, im) floats, then θ_r, ω_r, 1; b =
        # bw[_compact] = (w, θ_r, ω_r, 1) drops the real modes' imaginary parts (0)
        self._nz = nz = npr + nr
        self._compact = np.r_[0:2 * npr, 2 * npr:2 * nz:2, 2 * nz:2 * nz + 3]
        G = np.zeros((5, 2 * nz))       # u ↦ Λ⁻¹V⁻¹B u in the coordinates z
        pairs = (WB[0:2 * npr:2] + 1j * WB[1:2 * npr:2]) / lam[nr::2][:, None]
        G[:, :2 * npr] = np.ascontiguousarray(pairs.T).view(float)
        G[:, 2 * npr:2 * nz:2] = (WB[2 * npr:] / self._rates[:, None]).T
        self._G = G
        # the output map on bw: L·Vr on the modes' real (and the pairs' imaginary) parts, the rigid columns,
        # the δ0 part of the forces on the slot of 1
        self.LR = np.zeros((10, 2 * nz + 3))
        self.LR[:, self._compact[:ne]] = self.L[:, :ne] @ Vr
        self.LR[:, 2 * nz:2 * nz + 2] = self.L[:, ne:ne + 2]
        self.LR[:, 2 * nz + 2] = self.L[:, ne + 6:] @ self.s[ne + 6:]
        self._u = self.s[ne + 3:]                              # (τ, δ0) of the torques at hand
        self._forcing_stale = True                             # the forcing of (h, u) is to be rebuilt
        # Λ⁻¹V⁻¹B u of the torques at hand (one product u·G, as floats: a complex view) and the forcing
        # expm1(λh)·Λ⁻¹V⁻¹B u of a step (elementwise), in buffers the step uses
        self._gw = np.empty(2 * nz)
        self._g, self._c = self._gw.view(complex), np.empty(nz, dtype=complex)

    def _modal_factors(self, h):
        """(e^{λh}, expm1(λh)) of one λ of each complex pair, then of the real modes (complex, the real
        modes' with imaginary part 0), for step size h, cached per exact h.
        expm1 keeps full relative accuracy for the slow kernel modes (|λh| down to ~1e-11), where
        e^{λh} − 1 would keep none; e^{λh} = 1 + expm1(λh) is within an ulp of exp. The real modes' expm1
        is real (written into the real parts), the pairs' (two or so) in scalar complex arithmetic,
        expm1(λh) = 2 e^{λh/2} sinh(λh/2): numpy calls on two elements, or complex ones on the real
        modes, would cost more."""
        P = self._modal_cache.get(h)
        if P is not None:
            return P
        m1 = np.zeros(self._nz, dtype=complex)
        np.expm1(self._rates * h, out=m1.real[len(self._pairs):])
        half_h = 0.5 * h
        for k, lam in enumerate(self._pairs):
            x = lam * half_h
            m1[k] = 2.0 * cmath.exp(x) * cmath.sinh(x)
        if len(self._modal_cache) >= self.MODAL_CACHE_SIZE:
            self._modal_cache.clear()   # (cheaper per new h than keeping an order: a dict insert and nothing else)
        self._modal_cache[h] = P = (m1 + 1.0, m1)
        return P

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
        """Without the modal form, P(h): s = (e, θ_r, ω_r, f, τ, δ0) ↦ new (e, θ_r, ω_r), cached per exact h.

        Elastic rows: the matrix exponential is computed for key = h rounded to 9 significant
        digits and corrected to first order, P(key) + (h − key)·dP/dh(key) (error ~(h − key)²,
        |h − key| ≤ 5e-10 h): importers' steps, differences of time points, share one expm and the
        result depends on h alone. Rigid rows: closed form.
        """
        P = self._cache.get(h)
        if P is not None:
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

    def _new_torques(self, t):
        """Take the torques t (list of 3) into the state: rigid acceleration, input slots, overflow flag."""
        ne = self.ne
        self._tau = t
        self._f = self._rigid_acceleration(*t)
        self.s[ne + 2:ne + 6] = [self._f] + t
        self._huge_load = not sum(map(abs, t)) < HUGE
        if self.modal:
            self._forcing_stale = True
        else:
            self._snew[ne + 2:ne + 6] = self.s[ne + 2:ne + 6]

    def step(self, h: float, tau) -> None:
        # hot path (a co-simulation's steps): the torques of the last step again and a step size taken
        # before (its factors or propagator cached: an importer's h = t_next − t takes a few values that
        # differ in the last digits), both checked then, and no magnitude near overflow: the step's
        # products only
        if type(tau) is list and tau == self._tau and (h == self._h or h in self._known) \
                and not (self._huge_load or self._huge_state):
            self._step(h)
            self.time += h
            return
        super().step(h, tau)

    def _advance(self, h, tau):
        t = tau.tolist()
        if t != self._tau:
            if t != self._work_tau:
                self._commit_work(self.theta.tolist(), t)
            self._new_torques(t)
        if self._huge_load or self._huge_state:
            # expected overflow: torques (or a state left by them) near the float range, as the
            # reliability tests feed on purpose; the step then yields inf/nan outputs, which the
            # caller sees (the FMUs reject such a step and keep their state)
            with np.errstate(over="ignore", invalid="ignore"):
                self._step(h)
                self._huge_state = not np.abs(self.outputs).max() < HUGE
        else:
            self._step(h)

    def _step(self, h):
        if not self.modal:
            # two matrix-vector products into preallocated buffers; the propagator of the last step
            # size kept at hand
            if h != self._h:
                self._P = self._propagator(h)
                self._h = h
            s, snew, ne = self.s, self._snew, self.ne
            np.dot(self._P, s, out=snew[:ne + 2])
            np.dot(self.L, snew, out=self.outputs)
            self.s, self._snew = snew, s
            return
        # hot path: z ↦ μ z + c (c = expm1(λh) Λ⁻¹V⁻¹B u, kept while h and the torques stay), the rigid
        # mode in closed form, one real product for the outputs
        if h != self._h or self._forcing_stale:
            self._set_factors(h, self._forcing_stale)
        z = self._z
        z *= self._mu
        z += self._c
        bw, i, f, omega_r = self.bw, self._rigid_at, self._f, self._omega_r
        bw[i] = self._theta_r = self._theta_r + h * omega_r + 0.5 * h * h * f
        bw[i + 1] = self._omega_r = omega_r + h * f
        np.dot(self.LR, bw, out=self.outputs)

    def _set_factors(self, h, new_torques: bool):
        """The factors of step size h and the forcing of the torques at hand: u·G for new torques, then
        expm1(λh) times it elementwise."""
        if h != self._h:
            self._mu, self._m1 = self._modal_factors(h)
            self._h = h
        if new_torques:
            np.dot(self._u, self._G, out=self._gw)
        np.multiply(self._m1, self._g, out=self._c)
        self._forcing_stale = False

    def run(self, h, torques, energy: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """`Stepper.run` with the modal form's step inlined: the same operations as `step`, so the
        same bits, without the per-step calls (simulate's linear path); the energy outputs from the
        states of the rows (`_energy_rows`: equal to `energy`'s to rounding)."""
        torques = np.asarray(torques, dtype=float)
        if not self.modal or len(torques) == 0 or not np.abs(torques).sum(axis=1).max() < HUGE \
                or self._huge_state:
            return super().run(h, torques, energy)
        h, _ = self._check_step(h, torques[0])
        z, bw, i, LR = self._z, self.bw, self._rigid_at, self.LR
        dot, multiply, add = np.dot, np.multiply, np.add
        out = np.empty((len(torques), 10))
        states = np.empty((len(torques), len(bw))) if energy else None
        rows = torques.tolist()
        half_h2 = 0.5 * h * h
        time = self.time
        theta_r, omega_r = self._theta_r, self._omega_r
        f = None
        runs = [(0, self._work, self._work_tau, self._work_theta)]   # (row, committed work, torques, angles)
        for k, t in enumerate(rows):
            if t != self._tau or h != self._h or f is None:
                if t != self._tau:
                    if t != self._work_tau:
                        self._commit_work(out[k - 1, 0:3].tolist() if k else self.theta.tolist(), t)
                        runs.append((k, self._work, self._work_tau, self._work_theta))
                    self._new_torques(t)
                if h != self._h or self._forcing_stale:
                    self._set_factors(h, self._forcing_stale)
                mu, c, f = self._mu, self._c, self._f
            multiply(z, mu, out=z)
            add(z, c, out=z)
            bw[i] = theta_r = theta_r + h * omega_r + half_h2 * f
            bw[i + 1] = omega_r = omega_r + h * f
            dot(LR, bw, out=out[k])
            if energy:
                states[k] = bw
            time += h
        self._theta_r, self._omega_r = theta_r, omega_r
        self.time = time
        self.torque = torques[-1].copy()
        self.outputs[:] = out[-1]
        return out, np.where(out[:, 8:10] >= 0.0, 1, -1), \
            self._energy_rows(states[:, self._compact], out, runs) if energy else None

    def _energy_rows(self, states, out, runs):
        """The energy outputs (N, 3) of the rows of `run` from their modal states b (compact) and outputs."""
        with np.errstate(over="ignore", invalid="ignore"):   # as `energy`
            return self._energy_block(states, out, runs)

    def _energy_block(self, states, out, runs):
        ne, n = self.ne, len(states)
        # x = (e, ω_r, δ0) per row, where the forms are sparse (the elements' are nearly diagonal)
        x = np.empty((n, ne + 3))
        x[:, :ne] = states[:, :ne] @ self._Vr.T
        x[:, ne] = states[:, ne + 1]
        x[:, ne + 1:] = self.s[ne + 6:]
        x2, xb = x * x, x[:, self._coupled]
        stored = x2 @ self._S_diagonal + np.einsum("ki,ij,kj->k", xb, self._S_coupled, xb)
        energy = np.zeros((n, 3))
        energy[:, 2] = stored
        if self._dissipative:
            energy[:, 0] = x2 @ self._Q_diagonal + np.einsum("ki,ij,kj->k", xb, self._Q_coupled, xb)
            work = np.zeros(n)
            for (k, committed, tau, theta), end in zip(runs, [r[0] for r in runs[1:]] + [n]):
                if tau is not None and end > k:
                    work[k:end] = committed + (out[k:end, 0:3] - theta) @ tau
            energy[:, 1] = work - (stored - self._stored0)
        return energy

    def _memory(self):
        ne = self.ne
        # the energy account: committed work, the torques and angles of the run of equal torques under way, the
        # stored energy at t = 0
        work = np.array([*self._work_state(), self._stored0])
        if self.modal:
            return {"z": self.b[:ne], "rigid": np.array([self._theta_r, self._omega_r]),
                    "delta0": self.s[ne + 6:], "work": work}
        return {"s": self.s[:ne + 2], "delta0": self.s[ne + 6:], "work": work}

    def _restore(self, m):
        ne = self.ne
        self._set_work_state(m["work"][:7])
        self._stored0 = float(m["work"][7])
        if self.modal:
            i = self._rigid_at
            self.bw[:i] = 0.0           # (the real modes' imaginary parts, NaN after an overflow)
            self.bw[self._compact[:ne]] = m["z"]
            self._theta_r, self._omega_r = (float(v) for v in m["rigid"])
            self.bw[i:i + 2] = self._theta_r, self._omega_r
            self.s[ne + 6:] = m["delta0"]
            self.LR[:, i + 2] = self.L[:, ne + 6:] @ self.s[ne + 6:]
            self._energy_maps()
            self._tau = None            # the modal inputs V⁻¹B u (with δ0) are rebuilt at the next step
        else:
            self.s[:ne + 2] = m["s"]
            self.s[ne + 6:] = self._snew[ne + 6:] = m["delta0"]
        self._huge_state = True         # unknown magnitude: the next step checks it
