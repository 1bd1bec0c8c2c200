"""The meshes' own excitation and the mesh outputs (docs/model.md, "Mesh nonlinearity").

Each mesh i is indexed by the roll position of its driver, x_i = z·θ_driver/(2π) + mesh_phase_i
(mesh cycles; the pinion drives mesh 1, gear 3 on the intermediate shaft drives mesh 2), not by
time, so the excitation follows the actual speed, also through run-ups and reversals:
- the mesh stiffness factor s(x) (mean 1): a rectangular wave, two pairs in contact for the
  fraction contact_ratio − 1 at the start of each cycle (s_d = stiffness_ratio·s_s), one pair for
  the rest, with (contact_ratio − 1)·s_d + (2 − contact_ratio)·s_s = 1 so the mean stays c_i;
  the factor multiplies the whole element, c and cα alike (both scale with the pairs in contact);
- the static transmission error e(x) = Σ_k A_k sin(2πk·x), k = 1..3, a displacement along the
  line of action that the contact deflection is measured from.
The mesh outputs: the mesh frequency z·|ω_driver|/(2π) (Hz), the static mesh force of the applied
torques (quasi-static, rigid acceleration included, independent of stiffness and backlash) and
the dynamic factor F / F_static.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .train import GearTrain

TWO_PI = 2.0 * math.pi
DRIVERS = ((0, "z_1"), (1, "z_3"))   # (shaft index in θ, its teeth) of the driver of mesh 1, 2


@dataclass(frozen=True)
class MeshExcitation:
    """Stiffness wave and transmission error of one mesh, as functions of its roll position x."""

    shaft: int             # driving shaft (index into θ)
    teeth: int             # teeth of the driving gear
    phase: float           # x at zero driver angle (cycles)
    double: float          # fraction of a cycle with two pairs in contact; 0: constant stiffness
    factors: tuple         # stiffness factor (one pair, two pairs)
    ste: tuple             # A_1, A_2, A_3 (m)

    @property
    def varies(self) -> bool:
        return self.double > 0.0

    @property
    def has_ste(self) -> bool:
        return any(self.ste)

    def position(self, theta_driver: float) -> float:
        """Roll position x (mesh cycles) at driver angle θ (rad)."""
        return self.teeth * theta_driver / TWO_PI + self.phase

    def level(self, x: float) -> int:
        """Stiffness level at x: 1 with two pairs in contact, 0 with one (always 0 when constant)."""
        return int(self.varies and x - math.floor(x) < self.double)

    def zone(self) -> float:
        """Length (cycles) of the shorter stiffness zone; 1 when the stiffness is constant."""
        return min(self.double, 1.0 - self.double) if self.varies else 1.0

    def error(self, x: float) -> float:
        """Static transmission error e(x) (m)."""
        return sum(a * math.sin(TWO_PI * k * x) for k, a in enumerate(self.ste, 1) if a)

    def error_slope(self, x: float) -> float:
        """de/dx (m per mesh cycle)."""
        return sum(a * TWO_PI * k * math.cos(TWO_PI * k * x) for k, a in enumerate(self.ste, 1) if a)


def excitations(train: GearTrain) -> tuple[MeshExcitation, MeshExcitation]:
    """The excitation of both meshes from the train's parameters."""
    out = []
    for i, (shaft, teeth) in enumerate(DRIVERS, 1):
        ratio, contact = getattr(train, f"stiffness_ratio_{i}"), getattr(train, f"contact_ratio_{i}")
        double = contact - 1.0 if ratio != 1.0 and 1.0 < contact < 2.0 else 0.0
        single = 1.0 / (1.0 + double * (ratio - 1.0))
        out.append(MeshExcitation(shaft, getattr(train, teeth), getattr(train, f"mesh_phase_{i}"), double,
                                  (single, ratio * single) if double else (1.0, 1.0),
                                  tuple(getattr(train, f"{n}_{i}")
                                        for n in ("ste_amplitude", "ste_second", "ste_third"))))
    return out[0], out[1]


def static_force_map(train: GearTrain) -> np.ndarray:
    """S (2×3, 1/m): the static mesh forces F_static = S·τ (N) of torques τ (N·m).

    The train accelerates rigidly at a = u0ᵀτ / u0ᵀMu0 and the meshes carry G·F = τ − a·M·u0
    (statically determinate: no stiffness enters).
    """
    u0, M, G = train.rigid_mode, train.mass_matrix, train.mesh_vectors
    share = np.eye(3) - np.outer(M @ u0, u0) / (u0 @ M @ u0)
    return np.linalg.pinv(G) @ share


def static_forces(rows, tau) -> tuple[float, float]:
    """F_static = S·τ (N) for S as nested float rows (`static_force_map(...).tolist()`) and τ (3
    floats), summed left to right in floats, as the native FMU does (a BLAS product may fuse or
    reorder the operations): the step-by-step mesh outputs and the rows of `simulate` then agree
    to the bit."""
    t0, t1, t2 = tau
    (a0, a1, a2), (b0, b1, b2) = rows
    return a0 * t0 + a1 * t1 + a2 * t2, b0 * t0 + b1 * t1 + b2 * t2


def mesh_frequency(teeth: float, omega_driver: float) -> float:
    """Mesh frequency z·|ω_driver|/(2π) (Hz) of one mesh."""
    return teeth * abs(omega_driver) / TWO_PI


def dynamic_factor(force: float, static: float) -> float:
    """F / F_static (1) of one mesh; 0 when the static force is 0 (no load to refer to)."""
    return force / static if static != 0.0 else 0.0


def mesh_frequencies(train: GearTrain, omega) -> np.ndarray:
    """Mesh frequencies z_1·|ω_in|/(2π), z_3·|ω_mid|/(2π) (Hz), elementwise over rows of steps
    (`mesh_frequency` in numpy, the same operations)."""
    return np.array([train.z_1 * abs(omega[0]), train.z_3 * abs(omega[1])]) / TWO_PI


def dynamic_factors(force, static) -> np.ndarray:
    """F_i / F_static_i (1), elementwise over rows of steps (`dynamic_factor` in numpy); 0 where the
    static force is 0."""
    force, static = np.asarray(force, dtype=float), np.asarray(static, dtype=float)
    out = np.zeros(np.broadcast(force, static).shape)
    np.divide(force, static, out=out, where=static != 0.0)
    return out
