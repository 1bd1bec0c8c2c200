"""Solvers for the gear train with step-held torques, behind one stepping interface.

Every stepper advances the train by a step h with the torque vector τ held constant over the
step and exposes the outputs (θ, ω, δ, F) at the current time. Three methods:

- `MemoryStepper` ("memory"): the Caputo kernel as a positive sum of exponentials
  (`kernels.soe_kernel`) turns the elastic part of the train (mesh deflections, their rates and
  the kernel states) into a linear time-invariant system, advanced exactly with the matrix
  exponential (cached per step size); the rigid-body mode is advanced apart in closed form. Cost
  and memory per step are independent of the history length; any α_1, α_2 in [0, 1].
- `ModalStepper` ("modal"): the paper's method. Proportional coupling decouples the linear modes;
  each fractional modal oscillator is solved exactly with the modal responses of `series`,
  superposed over the load changes. Cost per step grows with the number of load changes.
- `ReferenceStepper` ("reference"): Newmark's average-acceleration rule with a product-trapezoid
  fractional integral of δ' over the whole history: O(n) per step, second order; for cross-checks.

All steppers share the conventions of `train.GearTrain` and start with the tooth elements relaxed.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from fractions import Fraction

import numpy as np
import scipy.linalg
import scipy.special
from threadpoolctl import threadpool_limits

from . import series
from .kernels import soe_kernel
from .mesh import dynamic_factors, mesh_frequencies, static_force_map
from .train import GearTrain, Parameter

SOLVERS = ("memory", "modal", "reference")
TOLERANCE = Parameter("tolerance", 1e-6, "1", "target relative accuracy of the memory solver's fractional kernel",
                      minimum=1e-12, maximum=1e-2, min_inclusive=True)
_FLOAT64 = np.dtype(np.float64)
_isfinite = math.isfinite
HUGE = 1e250         # |values| (SI units) beyond which a step's products may overflow
_SPLIT = 134217729.0   # 2**27 + 1: Veltkamp's constant, splits a double into two 26-bit halves
OUTPUT_NAMES = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
                "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")
MESH_OUTPUT_NAMES = ("contact_1", "contact_2", "mesh_frequency_1", "mesh_frequency_2",
                     "dynamic_factor_1", "dynamic_factor_2")   # Stepper.mesh_outputs()


def make_stepper(train: GearTrain, solver: str = "memory", *, tolerance: float = TOLERANCE.default,
                 event_tolerance=None, steps_per_mesh_cycle=None,
                 theta0=(0.0, 0.0, 0.0), omega0=(0.0, 0.0, 0.0), quasi_static_tau=None):
    """Create the stepper named `solver` for `train` at rest (or at theta0/omega0).

    quasi_static_tau: start in the quasi-static state of these torques (mesh deflections
    balancing them, no start-up transient) on top of theta0. A train with a nonlinear mesh
    (`GearTrain.mesh_features`) needs solver "memory" (`contact.ContactStepper`, with the
    event_tolerance and steps_per_mesh_cycle settings; None: their defaults).
    """
    classes = {"memory": MemoryStepper, "modal": ModalStepper, "reference": ReferenceStepper}
    if solver not in classes:
        raise ValueError(f"solver = {solver!r} is unknown; valid values: {', '.join(SOLVERS)}")
    initial = dict(theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
    features = train.mesh_features() if isinstance(train, GearTrain) else ()
    if features:
        if solver != "memory":
            raise ValueError(f"solver = {solver!r} supports only the linear mesh of constant stiffness (backlash, "
                             f"stiffness wave and transmission error at 0); got {', '.join(features)}; "
                             "use solver = 'memory'")
        from .contact import EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE, ContactStepper
        return ContactStepper(train, tolerance=tolerance,
                              event_tolerance=EVENT_TOLERANCE.default if event_tolerance is None else event_tolerance,
                              steps_per_mesh_cycle=(STEPS_PER_MESH_CYCLE.default if steps_per_mesh_cycle is None
                                                    else steps_per_mesh_cycle), **initial)
    kwargs = {"tolerance": tolerance} if solver == "memory" else {}
    return classes[solver](train, **initial, **kwargs)


def expm(A):
    """scipy.linalg.expm on one BLAS thread: the ~150×150 products gain nothing from threads, and
    on a busy machine a multi-threaded BLAS makes them ~100× slower (measured 0.42 s against 4 ms)."""
    with threadpool_limits(1, user_api="blas"):
        return scipy.linalg.expm(A)


def mesh_values(G, x):
    """Gᵀx (m or m/s) with every product rounded on its own, as written (a BLAS product may fuse
    multiply-adds): then a rotation that is rigid in floating point (Gᵀu0 == 0) gives exactly 0."""
    return (G * x[:, None]).sum(axis=0)


def _vector(name, value, n):
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} = {value!r} must be {n} finite numbers")
    return v


class Stepper:
    """Common interface: step(h, tau), time, outputs (θ(3), ω(3), δ(2), F(2)), get/set_state."""

    solver = ""

    def __init__(self, train: GearTrain, *, theta0, omega0, quasi_static_tau):
        if not isinstance(train, GearTrain):
            raise TypeError("train must be a fracgear.GearTrain")
        self.train = train
        self.G = train.mesh_vectors
        self.r = train.base_radii
        theta0 = _vector("theta0", theta0, 3)
        self.omega_initial = _vector("omega0", omega0, 3)
        self.delta_initial = mesh_values(self.G, theta0)
        self._check_initial("theta0", theta0, "rad", self.delta_initial, 1.0)
        if quasi_static_tau is not None:
            tau0 = _vector("quasi_static_tau", quasi_static_tau, 3)
            self.delta_initial = self.delta_initial + train.static_deflection(tau0)
            self._check_initial("quasi_static_tau", tau0, "N.m", self.delta_initial, 1.0)
        lowest = math.sqrt(train.modal_omega2[1])    # rad/s
        self._check_initial("omega0", self.omega_initial, "rad/s", mesh_values(self.G, self.omega_initial),
                            lowest if math.isfinite(lowest) else math.inf)
        self.theta_in_initial = float(theta0[0])
        self.static_map = static_force_map(train)
        self.torque = None              # torques held over the last step (None before the first step)
        self.time = 0.0
        self.outputs = np.zeros(10)
        self.theta = self.outputs[0:3]
        self.omega = self.outputs[3:6]
        self.delta = self.outputs[6:8]
        self.force = self.outputs[8:10]

    def _check_initial(self, name, value, unit, mesh, rate):
        """Refuse an initial state whose mesh deflections (mesh = δ, rate = 1) or relative speeds
        (mesh = Gᵀω, rate = lowest elastic natural frequency, so |v|/rate is the deflection it
        causes) reach the base radius of a mesh's pinion: a relative rotation of one radian,
        which no tooth contact can mean (the linear model is about deflections of micrometres).
        """
        r = self.r
        for i, (pair, limit) in enumerate(((("r_1", "r_2"), r[0]), (("r_3", "r_4"), r[2]))):
            if not abs(mesh[i]) < limit * rate:
                shafts = ("in", "mid") if i == 0 else ("mid", "out")
                what = (f"{pair[0]}·theta_{shafts[0]} − {pair[1]}·theta_{shafts[1]}" if rate == 1.0 else
                        f"{pair[0]}·omega_{shafts[0]} − {pair[1]}·omega_{shafts[1]}")
                where = "m" if rate == 1.0 else "m/s"
                raise ValueError(
                    f"{name} = {tuple(value.tolist())!r} {unit} is out of range for the linear tooth model: "
                    f"mesh {i + 1} gets {what} = {mesh[i]:.3g} {where}"
                    + ("" if rate == 1.0 else f" (a deflection of about {abs(mesh[i]) / rate:.3g} m)")
                    + f"; valid range |{what}| < {limit * rate:.3g} {where} (deflections below the base "
                    f"radius {pair[0]} = {limit:.4g} m, a relative rotation of one radian)")

    def _angles(self, theta_in, delta):
        """θ from the pinion angle and the mesh deflections (no cancellation for large rotations)."""
        r = self.r
        theta_mid = (r[0] * theta_in - delta[0]) / r[1]
        return theta_in, theta_mid, (r[2] * theta_mid - delta[1]) / r[3]

    def _set_outputs(self, theta_in, omega, delta, force):
        self.theta[:] = self._angles(theta_in, delta)
        self.omega[:] = omega
        self.delta[:] = delta
        self.force[:] = force

    @staticmethod
    def _check_step(h, tau):
        h = float(h)
        if not 0.0 < h < math.inf:   # also rejects NaN
            raise ValueError(f"step size h = {h!r} is out of range; valid range (0, inf) s")
        if type(tau) is np.ndarray and tau.dtype is _FLOAT64 and tau.shape == (3,):
            # hot path (simulate, the FMUs): a float64 vector is used as is, as np.asarray would;
            # three scalar checks cost a fraction of np.all(np.isfinite(...))
            t0, t1, t2 = tau.tolist()
            if _isfinite(t0) and _isfinite(t1) and _isfinite(t2):
                return h, tau
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (3,) or not np.all(np.isfinite(tau)):
            raise ValueError(f"torques (tau_in, tau_mid, tau_out) = {tau.tolist()!r} must be 3 finite numbers (N.m)")
        return h, tau

    def contact_state(self) -> np.ndarray:
        """Per mesh: 1 front flank transmitting, 0 separated, −1 back flank (the linear two-sided
        mesh is always closed: the sign of its force tells the flank)."""
        return np.where(self.force >= 0.0, 1, -1)

    def mesh_outputs(self, tau=None) -> list:
        """contact_1, contact_2 (int), mesh_frequency_1, _2 (Hz), dynamic_factor_1, _2 (1): the
        dynamic factor refers to the static force of the torques of the last step (before the first
        step: of `tau`, zeros if None)."""
        tau = self.torque if self.torque is not None else (np.zeros(3) if tau is None else np.asarray(tau, dtype=float))
        with np.errstate(over="ignore", invalid="ignore"):   # torques near the float range (reliability tests)
            return (self.contact_state().tolist() + mesh_frequencies(self.train, self.omega).tolist()
                    + dynamic_factors(self.force, self.static_map @ tau).tolist())

    def step(self, h, tau):
        """Advance by h (s) with torques tau = (τ_in, τ_mid, τ_out) (N·m) held over the step."""
        h, tau = self._check_step(h, tau)
        self._advance(h, tau)
        self.torque = tau.copy()
        self.time += h

    # --- state ----------------------------------------------------------------------------
    def _signature(self):
        return {"solver": self.solver, "parameters": self.train.as_dict()}

    def get_state(self) -> dict:
        """Deep copy of the complete solver state (plain floats and numpy arrays)."""
        return {"signature": self._signature(), "time": self.time, "outputs": self.outputs.copy(),
                "torque": None if self.torque is None else self.torque.copy(),
                **{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._memory().items()}}

    def set_state(self, state: dict) -> None:
        """Restore a state from get_state(); ValueError if it belongs to another solver or parameter set."""
        if state.get("signature") != self._signature():
            raise ValueError("the state was saved by a stepper with a different solver or different parameters")
        self._restore({k: v for k, v in state.items() if k not in ("signature", "time", "outputs", "torque")})
        self.time = float(state["time"])
        torque = state.get("torque")
        self.torque = None if torque is None else np.array(torque, dtype=float)
        self.outputs[:] = state["outputs"]


class MemoryStepper(Stepper):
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
    _CACHE_SIZE = 16
    FASTEST_FLOOR = 1e5   # rad/s: kernel accurate for responses down to ~1/(27·1e5) s (steps ≥ 1 µs)

    def __init__(self, train, *, tolerance=TOLERANCE.default, theta0=(0, 0, 0), omega0=(0, 0, 0), quasi_static_tau=None):
        super().__init__(train, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self._build_kernels(tolerance)
        self._build_geometry()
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
        self._tau = None                # torques of the last step (as a list)
        self._huge_load = self._huge_state = False   # magnitudes that can overflow (see _advance)
        self._h = None                  # step size of the propagator in use (hot path of _advance)
        self._cache = OrderedDict()     # exact h -> P(h)
        self._expm_cache = OrderedDict()  # rounded h -> (expm rows, their h-derivative)
        # relaxed element: at t = 0 nothing has built up, not even in the fast (dashpot) part
        self._set_outputs(self.theta_in_initial, self.omega_initial, self.delta_initial,
                          train.stiffnesses * self.delta_initial)

    def _build_kernels(self, tolerance):
        self.tolerance = TOLERANCE.check(tolerance)
        # the kernel must be right from the highest natural frequency and from the shortest step on:
        # a load step is answered at t = h, 2h, …, where a slow train still sees D^α at ~1/h
        fastest = max(math.sqrt(self.train.modal_omega2[-1]), self.FASTEST_FLOOR)
        self.kernels = [soe_kernel(a, self.tolerance, fastest=fastest) for a in self.train.alphas]

    def _build_geometry(self):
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
            if len(self._expm_cache) > self._CACHE_SIZE:
                self._expm_cache.popitem(last=False)
        else:
            self._expm_cache.move_to_end(key)
        return maps

    def _rigid_acceleration(self, t0, t1, t2):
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
        if len(self._cache) > self._CACHE_SIZE:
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

    def _signature(self):
        # the kernel nodes depend on the tolerance: a state of another tolerance is incompatible
        return {**super()._signature(), "tolerance": self.tolerance}

    def _memory(self):
        ne = self.ne
        return {"s": self.s[:ne + 2], "delta0": self.s[ne + 6:]}

    def _restore(self, m):
        ne = self.ne
        self.s[:ne + 2] = m["s"]
        self.s[ne + 6:] = self._snew[ne + 6:] = m["delta0"]
        self._huge_state = True         # unknown magnitude: the next step checks it


class ReferenceStepper(Stepper):
    """Full-history reference: Newmark average acceleration + product-trapezoid fractional integral.

    D^α δ = I^{1−α}[δ'] with δ' = Gᵀω known at every step; I^β of the piecewise-linear
    interpolant of δ' is integrated exactly (product trapezoid rule). Each step solves the 3×3
    implicit system for the new acceleration. The torque is held over the step: the trapezoid
    rule averages the accelerations just after t_n (with the new τ, from the state at t_n) and at
    t_{n+1}, so a torque step is not averaged with the previous torque. The weights depend on the
    step count, so the step size must stay constant. Cost O(n) per step, O(N²) in all; second
    order for step-held loads.
    """

    solver = "reference"

    def __init__(self, train, *, theta0=(0, 0, 0), omega0=(0, 0, 0), quasi_static_tau=None):
        super().__init__(train, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        tr = train
        self.beta = 1.0 - tr.alphas
        self.M = tr.mass_matrix
        self.h = None
        self.n = 0
        self.theta_in = self.theta_in_initial
        self.delta_now = self.delta_initial.copy()
        self.omega_now = self.omega_initial.copy()
        self.rates = [self.G.T @ self.omega_now]   # history of δ' at t_0..t_n
        self.frac = np.zeros(2)                      # D^α δ at t_n
        self._set_outputs(self.theta_in, self.omega_now, self.delta_now, tr.stiffnesses * self.delta_now)

    def _forces(self, delta, frac):
        return self.train.stiffnesses * delta + self.train.c_alphas * frac

    def _weights(self, n):
        """Product-trapezoid weights a_{j,n}, j = 0..n, for I^β at t_n (per mesh), times h^β/Γ(β+2)."""
        out = np.empty((2, n + 1))
        j = np.arange(n + 1, dtype=float)
        for i, b in enumerate(self.beta):
            k = n - j
            w = (k + 1) ** (b + 1) - 2 * k ** (b + 1) + np.abs(k - 1) ** (b + 1)
            w[0] = (n - 1) ** (b + 1) - (n - 1 - b) * n ** b
            w[n] = 1.0
            out[i] = w * self.h ** b / scipy.special.gamma(b + 2)
        return out

    def _advance(self, h, tau):
        if self.h is None:
            self.h = h
        elif not math.isclose(h, self.h, rel_tol=1e-12):
            raise ValueError(f"step size h = {h!r}: the reference solver needs a constant step ({self.h!r})")
        h = self.h
        G, M = self.G, self.M
        c, ca = self.train.stiffnesses, self.train.c_alphas
        # acceleration just after t_n: the held torque of this step against the forces at t_n
        acc = np.linalg.solve(M, tau - G @ self._forces(self.delta_now, self.frac))
        n = self.n + 1
        w = self._weights(n)
        hist = np.array(self.rates)  # (n, 2): δ' at t_0..t_{n-1}
        known = np.einsum("ij,ji->i", w[:, :n], hist)
        # predictors (everything but the new acceleration a)
        th_in_p = self.theta_in + h * self.omega_now[0] + h * h / 4 * acc[0]
        delta_p = self.delta_now + G.T @ (h * self.omega_now + h * h / 4 * acc)
        omega_p = self.omega_now + h / 2 * acc
        wn = w[:, n]
        # F = c(δ_p + h²/4 Gᵀa) + cα(known + wn (Gᵀω_p + h/2 Gᵀa))
        F_p = c * delta_p + ca * (known + wn * (G.T @ omega_p))
        S = M + G @ np.diag(c * h * h / 4 + ca * wn * h / 2) @ G.T
        a = np.linalg.solve(S, tau - G @ F_p)
        self.theta_in = th_in_p + h * h / 4 * a[0]
        self.delta_now = delta_p + h * h / 4 * (G.T @ a)
        self.omega_now = omega_p + h / 2 * a
        rate = G.T @ self.omega_now
        self.frac = known + wn * rate
        self.rates.append(rate)
        self.n = n
        self._set_outputs(self.theta_in, self.omega_now, self.delta_now, self._forces(self.delta_now, self.frac))

    def _memory(self):
        return {"h": self.h, "n": self.n, "theta_in": self.theta_in, "delta_now": self.delta_now,
                "omega_now": self.omega_now, "rates": np.array(self.rates), "frac": self.frac}

    def _restore(self, m):
        self.h, self.n, self.theta_in = m["h"], int(m["n"]), float(m["theta_in"])
        self.delta_now = np.array(m["delta_now"], dtype=float)
        self.omega_now = np.array(m["omega_now"], dtype=float)
        self.rates = list(np.array(m["rates"], dtype=float))
        self.frac = np.array(m["frac"], dtype=float)


class ModalStepper(Stepper):
    """The paper's fractional modal solution, exact for step-held torques.

    With proportional coupling the mass-normalised modes φ_s decouple the train:
    ξ_s'' + a_s D^α ξ_s + b_s ξ_s = φ_sᵀτ, a_s = κ ω_s², b_s = ω_s². From ξ_s(0), ξ̇_s(0) (Caputo,
    element relaxed) and load jumps Δf_k at t_k:
        ξ = ξ0 (1 − b S(t)) + ξ̇0 ζ(t) + Σ_k Δf_k S(t − t_k),  S = ∫ζ (unit-step response),
        ξ̇ = −b ξ0 ζ + ξ̇0 η + Σ_k Δf_k ζ(t − t_k),
        ξ̈ = −b ξ0 η + ξ̇0 η' + Σ_k Δf_k η(t − t_k),
    and the modal mesh load Q_s = f_s − ξ̈_s gives the tooth forces F = G⁺ M Φ Q.
    The rigid mode (b = 0) is integrated in closed form.
    """

    solver = "modal"

    def __init__(self, train, *, theta0=(0, 0, 0), omega0=(0, 0, 0), quasi_static_tau=None):
        if not train.is_proportional:
            raise ValueError("solver = 'modal' needs proportional coupling (alpha_1 == alpha_2 and "
                             "c_alpha_1/c_1 == c_alpha_2/c_2); use solver = 'memory' for this parameter set")
        super().__init__(train, theta0=theta0, omega0=omega0, quasi_static_tau=quasi_static_tau)
        self.Phi = train.mode_shapes
        M = train.mass_matrix
        self.b = train.modal_omega2
        self.a = train.modal_omega_alpha2
        # within 1e-13 of 1 the branch-cut quadrature of `series` meets its pole: use α = 1 there
        # (the responses change by ~3(1 − α) relative)
        self.alpha = 1.0 if train.alpha_1 > 1.0 - 1e-13 else train.alpha_1
        theta0 = np.array(self._angles(self.theta_in_initial, self.delta_initial))
        self.xi0 = self.Phi.T @ M @ theta0
        self.xidot0 = self.Phi.T @ M @ self.omega_initial
        self.force_map = np.linalg.pinv(self.G) @ M @ self.Phi  # F = force_map @ Q
        self.delta_map = self.G.T @ self.Phi[:, 1:]             # δ from the elastic modes only
        self.jump_times = np.zeros(0)
        self.jumps = np.zeros((0, 3))   # modal load jumps Δf_k
        self.load = np.zeros(3)         # current modal load
        self._set_outputs(self.theta_in_initial, self.omega_initial, self.delta_initial,
                          train.stiffnesses * self.delta_initial)

    def _advance(self, h, tau):
        f = self.Phi.T @ tau
        if not np.array_equal(f, self.load):
            self.jump_times = np.append(self.jump_times, self.time)
            self.jumps = np.vstack([self.jumps, f - self.load])
            self.load = f
        self._evaluate(self.time + h)

    def _evaluate(self, t):
        lags = t - self.jump_times
        xi, xid, xidd = np.empty(3), np.empty(3), np.empty(3)
        # rigid mode: ξ'' = f
        df = self.jumps[:, 0]
        xi[0] = self.xi0[0] + self.xidot0[0] * t + df @ (lags ** 2) / 2
        xid[0] = self.xidot0[0] + df @ lags
        xidd[0] = self.load[0]
        times = np.concatenate(([t], lags))
        for s in (1, 2):
            S, z, e, er = series.modal_responses(times, self.alpha, self.a[s], self.b[s])
            x0, v0, b, df = self.xi0[s], self.xidot0[s], self.b[s], self.jumps[:, s]
            xi[s] = x0 * (1 - b * S[0]) + v0 * z[0] + df @ S[1:]
            xid[s] = -b * x0 * z[0] + v0 * e[0] + df @ z[1:]
            xidd[s] = -b * x0 * e[0] + v0 * er[0] + df @ e[1:]
        Q = self.load - xidd
        Q[0] = 0.0
        theta_in = self.Phi[0] @ xi
        delta = self.delta_map @ xi[1:]
        self._set_outputs(theta_in, self.Phi @ xid, delta, self.force_map @ Q)

    def _memory(self):
        return {"jump_times": self.jump_times, "jumps": self.jumps, "load": self.load}

    def _restore(self, m):
        self.jump_times = np.array(m["jump_times"], dtype=float)
        self.jumps = np.array(m["jumps"], dtype=float).reshape(-1, 3)
        self.load = np.array(m["load"], dtype=float)
