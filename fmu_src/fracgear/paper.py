"""The seed paper reproduced: the modal table and Figures 2–7 of Hedrih & Nikolić-Stanojević (2010).

Computation and presentation are kept apart:

* `modal_table(train)` returns the linear modes of a `GearTrain` as a plain dict (JSON-ready);
  `format_modal_table(table)` renders it as text. Used by `fracgear modes`.
* `figure_data(...)` computes the fractional time components η_s, ζ_s and the free modal
  responses ξ_s for the figures (through `fracgear.series`); `make_figures(out_dir)` plots them.
  Used by `fracgear figures`.

Mode numbering follows the library: s = 0 is the rigid-body mode (ω_0 = 0), s = 1, 2 the elastic
modes. The paper numbers its three "oscillating" modes 1, 2, 3; the corrected model has only two
elastic modes, so the paper's first and second modes are our s = 1 and s = 2, and the paper's third
figure (Figure 6) is drawn for the rigid mode, for which η = 1 and ζ = t for every α
(see docs/model.md).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .train import PARAMETERS, GearTrain

MODE_NAMES = ("rigid", "elastic 1", "elastic 2")
DOF_NAMES = ("pinion (J1)", "intermediate (J2+J3)", "output (J4)")
FIGURE_ALPHAS = (0.0, 0.1, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0)   # Figures 4–6 of the paper
FIGURE3_ALPHAS = (0.25, 0.5, 0.75)                          # Figure 3 of the paper


# ------------------------------------------------------------------------------------------
# modal table (fracgear modes)
# ------------------------------------------------------------------------------------------
def _to_list(a):
    """ndarray → nested lists of float with NaN → None (JSON has no NaN)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        v = float(a)
        return None if not math.isfinite(v) else v
    return [_to_list(x) for x in a]


def modal_table(train: GearTrain | None = None) -> dict:
    """The linear modes of the train and their fractional modal coefficients, as a JSON-ready dict.

    Keys (one entry per mode, rigid mode s = 0 first, where a list is per mode):

    ``frequencies_hz``          natural frequencies f_s = ω_s/2π (Hz)
    ``omega_rad_s``             ω_s (rad/s)
    ``omega2``                  ω_s² (rad²/s²) = b of the modal equation
    ``omega0_squared``          reference ω0² = c_1·r_1²/J_1 (rad²/s²; the paper's (2.6) corrected)
    ``u``                       u_s = ω_s²/ω0² (the paper's frequency-equation roots)
    ``omega_alpha2``            ω_αs² = φ_sᵀ(Σ cα_i g_i g_iᵀ)φ_s (s^(α−2)) = a of the modal equation
    ``omega_alpha``             ω_αs = √ω_αs² (s^(α/2−1))
    ``mode_shapes``             3×3, one row per mode: (θ_in, θ_mid, θ_out) amplitudes normalised so that
                                the pinion entry is 1 (for a mode with a vanishing pinion entry: the
                                largest entry is 1, see ``mode_shape_normalisation``)
    ``mode_shapes_mass_normalised``  3×3 rows φ_sᵀ with Φᵀ M Φ = I (units 1/√(kg·m²))
    ``mesh_deflections``        2 per mode: δ_i = g_iᵀφ_s for the pinion-normalised shape (m per rad of pinion)
    ``strain_energy_share``     2 per mode: ½c_iδ_i² / Σ_j ½c_jδ_j²; None for the rigid mode (no strain)
    ``proportional``            True when α_1 = α_2 and cα_1/c_1 = cα_2/c_2: the modes then decouple
    ``kappa``                   cα_i/c_i per mesh (s^α_i)
    ``alpha``                   α_i per mesh
    """
    train = GearTrain() if train is None else train
    w2 = train.modal_omega2
    phi = train.mode_shapes                      # columns, mass-normalised
    wa2 = train.modal_omega_alpha2
    r = train.base_radii
    omega0_sq = train.c_1 * r[0] ** 2 / train.J_1

    shapes, normalisation = [], []
    for s in range(3):
        v = phi[:, s]
        if abs(v[0]) > 1e-9 * np.max(np.abs(v)):
            shapes.append(v / v[0])
            normalisation.append("pinion")
        else:   # pinion at a node of this mode (possible for unusual parameters)
            k = int(np.argmax(np.abs(v)))
            shapes.append(v / v[k])
            normalisation.append(DOF_NAMES[k])
    shapes = np.array(shapes)

    G = train.mesh_vectors
    deflections = shapes @ G                     # (mode, mesh): δ_i = g_iᵀ A_s
    energy = 0.5 * train.stiffnesses * deflections ** 2
    shares = np.full((3, 2), np.nan)
    for s in range(3):
        total = energy[s].sum()
        if s > 0 and total > 0:
            shares[s] = energy[s] / total
    return {
        "parameters": train.as_dict(),
        "base_radii_m": _to_list(r),
        "ratios": {"i_12": float(train.ratios[0]), "i_34": float(train.ratios[1]), "i": float(train.ratios[2])},
        "modes": list(MODE_NAMES),
        "frequencies_hz": _to_list(train.natural_frequencies()),
        "omega_rad_s": _to_list(np.sqrt(w2)),
        "omega2": _to_list(w2),
        "omega0_squared": float(omega0_sq),
        "u": _to_list(w2 / omega0_sq),
        "omega_alpha2": _to_list(wa2),
        "omega_alpha": _to_list(np.sqrt(np.maximum(wa2, 0.0))),
        "mode_shapes": _to_list(shapes),
        "mode_shape_normalisation": normalisation,
        "mode_shapes_mass_normalised": _to_list(phi.T),
        "mesh_deflections": _to_list(deflections),
        "strain_energy_share": _to_list(shares),
        "proportional": train.is_proportional,
        "kappa": _to_list(train.c_alphas / train.stiffnesses),
        "alpha": _to_list(train.alphas),
    }


def format_modal_table(table: dict) -> str:
    """Readable text rendering of `modal_table`."""
    def f(x, fmt):
        return f"{'—':>7}" if x is None else format(x, fmt)

    lines = []
    p = table["parameters"]
    r = table["base_radii_m"]
    lines.append("Linear modes of the two-stage gear train (θ_in, θ_mid, θ_out; rigid mode s = 0)")
    lines.append(f"  base radii r1..r4 = {', '.join(f'{x * 1e3:.3f}' for x in r)} mm;  "
                 f"ratio i = {table['ratios']['i']:.4f};  ω0² = c1·r1²/J1 = {table['omega0_squared']:.6g} rad²/s²")
    lines.append("")
    head = (f"{'s':>2}  {'mode':<10} {'f_s [Hz]':>11} {'ω_s [rad/s]':>12} {'u_s':>9} {'ω_αs²':>11}"
            f"   {'A_in':>7} {'A_mid':>8} {'A_out':>8}   {'E_mesh1':>7} {'E_mesh2':>7}")
    lines.append(head)
    lines.append("-" * len(head))
    for s in range(3):
        A = table["mode_shapes"][s]
        sh = table["strain_energy_share"][s]
        lines.append(
            f"{s:>2}  {table['modes'][s]:<10} {table['frequencies_hz'][s]:>11.2f} {table['omega_rad_s'][s]:>12.1f}"
            f" {table['u'][s]:>9.5f} {table['omega_alpha2'][s]:>11.5g}"
            f"   {A[0]:>7.4f} {A[1]:>8.4f} {A[2]:>8.4f}   {f(sh[0], '>7.1%')} {f(sh[1], '>7.1%')}")
    lines.append("")
    lines.append("  A_*: amplitudes normalised to the pinion (θ_mid/θ_in, θ_out/θ_in); E_mesh*: share of the")
    lines.append("  modal strain energy carried by each mesh; ω_αs² = φ_sᵀ(Σ cα_i g_i g_iᵀ)φ_s in s^(α−2) (mass-normalised φ).")
    kap = table["kappa"]
    al = table["alpha"]
    if table["proportional"]:
        lines.append(f"  Coupling is proportional (α = {al[0]:g}, κ = cα/c = {kap[0]:.6g} s^α on both meshes): the modal")
        lines.append("  equations ξ_s'' + ω_αs² D^α ξ_s + ω_s² ξ_s = φ_sᵀτ decouple.")
    else:
        lines.append(f"  Coupling is NOT proportional (α = {al[0]:g}, {al[1]:g}; κ = {kap[0]:.6g}, {kap[1]:.6g}): the")
        lines.append("  fractional terms couple the linear modes; only a solver in physical coordinates is exact.")
    return "\n".join(lines)

