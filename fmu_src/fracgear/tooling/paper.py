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
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.train import GearTrain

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
    lines.append("  modal strain energy carried by each mesh; ω_αs² = φ_sᵀ(Σ cα_i g_i g_iᵀ)φ_s in s^(α−2) "
                 "(mass-normalised φ).")
    kap = table["kappa"]
    al = table["alpha"]
    if table["proportional"]:
        lines.append(f"  Coupling is proportional (α = {al[0]:g}, κ = cα/c = {kap[0]:.6g} s^α on both meshes): "
                     "the modal")
        lines.append("  equations ξ_s'' + ω_αs² D^α ξ_s + ω_s² ξ_s = φ_sᵀτ decouple.")
    else:
        lines.append(f"  Coupling is NOT proportional (α = {al[0]:g}, {al[1]:g}; κ = {kap[0]:.6g}, {kap[1]:.6g}): the")
        lines.append("  fractional terms couple the linear modes; only a solver in physical coordinates is exact.")
    return "\n".join(lines)

# ------------------------------------------------------------------------------------------
# data for the figures (fracgear figures)
# ------------------------------------------------------------------------------------------
def figure_train(base: GearTrain, alpha: float, scaling: str = "matched") -> GearTrain:
    """The train used for the curve of fractional order α (same α on both meshes, proportional coupling).

    ``scaling="matched"``: cα_i = c_i·ĉ/ω_1^α with ĉ = κ_ref·ω_1^{α_ref} taken from mesh 1 of `base`
    (κ = cα/c), so that the dimensionless fractional coefficient κω_1^α of the first elastic mode is
    the same for every α. ``scaling="fixed"``: cα_i of `base` for every α (needs cα_1/c_1 = cα_2/c_2).
    """
    values = base.as_dict()
    if scaling == "matched":
        w1 = math.sqrt(base.modal_omega2[1])
        c_hat = base.c_alpha_1 / base.c_1 * w1 ** base.alpha_1
        values.update(c_alpha_1=base.c_1 * c_hat / w1 ** alpha, c_alpha_2=base.c_2 * c_hat / w1 ** alpha)
    elif scaling == "fixed":
        k = base.c_alphas / base.stiffnesses
        if not math.isclose(k[0], k[1], rel_tol=1e-12):
            raise ValueError("--scaling fixed needs proportional coupling, c_alpha_1/c_1 = c_alpha_2/c_2 "
                             f"(got {k[0]:.6g} and {k[1]:.6g} s^alpha); use --scaling matched")
    else:
        raise ValueError(f"scaling must be 'matched' or 'fixed', not {scaling!r}")
    values.update(alpha_1=alpha, alpha_2=alpha)
    return GearTrain.from_dict(values)


def modal_coefficients(train: GearTrain, s: int) -> tuple[float, float]:
    """(a, b) = (ω_αs², ω_s²) of the modal equation ξ'' + a D^α ξ + b ξ = 0 (proportional coupling)."""
    if not train.is_proportional:
        raise ValueError("the modal equations decouple only for proportional coupling "
                         "(alpha_1 = alpha_2 and c_alpha_1/c_1 = c_alpha_2/c_2)")
    return float(train.modal_omega_alpha2[s]), float(train.modal_omega2[s])


def time_components(t, alpha: float, a: float, b: float) -> dict:
    """η, ζ, the step response S and the free responses of one fractional modal oscillator.

    Returns arrays ``eta`` = L⁻¹[p/D], ``zeta`` = L⁻¹[1/D], ``step`` = L⁻¹[1/(pD)],
    D = p² + a p^α + b, and the two unit free responses
    ``free_x0`` = 1 − b·S (Caputo, ξ0 = 1, ξ̇0 = 0) and ``free_v0`` = ζ (ξ0 = 0, ξ̇0 = 1).
    The paper's Riemann–Liouville reading of ξ0 = 1 is ``eta``. Rigid mode (a = b = 0): η = 1, ζ = t.
    Computed by `fracgear.series` (extended-precision series where it is exact, residues plus branch
    cut where the series would cancel).
    """
    t = np.asarray(t, dtype=float)
    if a == 0.0 and b == 0.0:
        eta, zeta, step = np.ones_like(t), t.copy(), t ** 2 / 2
    else:
        from ..solvers import series

        step, zeta, eta = series.modal_responses(t, alpha, a, b)[:3]
        step, zeta, eta = (np.asarray(x, dtype=float) for x in (step, zeta, eta))
    return {"eta": eta, "zeta": zeta, "step": step, "free_x0": 1.0 - b * step, "free_v0": zeta}


@dataclass
class Curves:
    """Time components of mode s for one α on a time grid (t in s)."""

    s: int
    alpha: float
    a: float
    b: float
    t: np.ndarray
    eta: np.ndarray
    zeta: np.ndarray
    xi: np.ndarray        # ξ_s/ξ0s, Caputo, for ξ̇0s = v_ratio·ξ0s
    xi_rl: np.ndarray     # the paper's reading ξ0s·η + ξ̇0s·ζ
    v_ratio: float


class FigureData:
    """Computes (and caches) the curves of Figures 3–7 for a base train."""

    def __init__(self, train: GearTrain | None = None, scaling: str = "matched", points: int = 600,
                 periods: float = 8.0, surface_alphas: int = 21, surface_points: int = 200,
                 surface_periods: float = 4.0):
        self.train = GearTrain() if train is None else train
        self.scaling = scaling
        self.points = int(points)
        self.periods = periods
        self.surface_alphas = int(surface_alphas)
        self.surface_points = int(surface_points)
        self.surface_periods = surface_periods
        self.omega = np.sqrt(self.train.modal_omega2)
        figure_train(self.train, 0.5, scaling)      # validate the scaling choice early
        self._cache = {}

    def window(self, s: int, periods: float | None = None) -> float:
        """End time (s) of the plots of mode s: `periods` periods of that mode (rigid: of mode 1)."""
        w = self.omega[s] if s > 0 else self.omega[1]
        return (self.periods if periods is None else periods) * 2 * math.pi / w

    def curves(self, s: int, alpha: float, t=None) -> Curves:
        t = np.linspace(0.0, self.window(s), self.points) if t is None else np.asarray(t, dtype=float)
        key = (s, float(alpha), t.size, float(t[0]), float(t[-1]))
        if key not in self._cache:
            tr = figure_train(self.train, alpha, self.scaling)
            a, b = modal_coefficients(tr, s)
            if s == 0:
                a = b = 0.0
            c = time_components(t, alpha, a, b)
            v = self.omega[s] if s > 0 else self.omega[1]        # ξ̇0 = ω_s ξ0 (rigid: ω_1 ξ0)
            self._cache[key] = Curves(s, float(alpha), a, b, t, c["eta"], c["zeta"],
                                      c["free_x0"] + v * c["free_v0"], c["eta"] + v * c["zeta"], v)
        return self._cache[key]

    def surface(self, s: int, which: str = "xi"):
        """(alphas, t, Z[alpha, t]) for Figure 7."""
        alphas = np.linspace(0.0, 1.0, self.surface_alphas)
        t = np.linspace(0.0, self.window(s, self.surface_periods), self.surface_points)
        Z = np.array([getattr(self.curves(s, al, t), which) for al in alphas])
        return alphas, t, Z

    def jobs(self, keys):
        """The (s, α, t) evaluations that the figures `keys` need (t None: the default grid of mode s)."""
        jobs = []
        for k in keys:
            if k == "3":
                jobs += [(s, al, None) for s in (1, 2) for al in FIGURE3_ALPHAS]
            elif k in ("4", "5"):
                jobs += [(int(k) - 3, al, None) for al in FIGURE_ALPHAS]
            elif k == "caputo":
                jobs += [(1, al, None) for al in (0.0, 0.5, 1.0)]
            elif k == "7":
                for s in (1, 2):
                    t = np.linspace(0.0, self.window(s, self.surface_periods), self.surface_points)
                    jobs += [(s, float(al), t) for al in np.linspace(0.0, 1.0, self.surface_alphas)]
        unique, seen = [], set()
        for s, al, t in jobs:
            key = (s, al, None if t is None else t.size)
            if key not in seen:
                seen.add(key)
                unique.append((s, al, t))
        return unique

# ------------------------------------------------------------------------------------------
# plotting (matplotlib Figure objects, no pyplot state)
# ------------------------------------------------------------------------------------------
FIGURES = ("2", "3", "4", "5", "6", "7", "caputo")
FILENAMES = {
    "2": "fig2_eigen_amplitudes.png",
    "3": "fig3_time_components.png",
    "4": "fig4_mode1.png",
    "5": "fig5_mode2.png",
    "6": "fig6_mode0_rigid.png",
    "7": "fig7_surfaces.png",
    "caputo": "fig_caputo_vs_rl.png",
}


def _alpha_colour(alpha):
    from matplotlib import colormaps

    return colormaps["viridis"](0.05 + 0.85 * alpha)


def _w_ref(data: FigureData, s: int) -> float:
    """ω used to scale time and ζ for mode s (ω_1 for the rigid mode)."""
    return data.omega[s] if s > 0 else data.omega[1]


def _mode_label(data: FigureData, s: int) -> str:
    if s == 0:
        return "rigid mode $s = 0$"
    return f"elastic mode $s = {s}$, $f_{s}$ = {data.omega[s] / (2 * math.pi):.1f} Hz"


def _time_axes(ax, data: FigureData, s: int):
    """Bottom axis t in ms, top axis the dimensionless ω_s·t (ω_1·t for the rigid mode)."""
    w = _w_ref(data, s)
    ax.set_xlabel("time $t$ [ms]", fontsize=9)
    top = ax.secondary_xaxis("top", functions=(lambda x, w=w: x * 1e-3 * w, lambda y, w=w: y / w * 1e3))
    top.set_xlabel(rf"dimensionless time $\omega_{s if s > 0 else 1}\,t$ [–]", fontsize=8, labelpad=2)
    top.tick_params(labelsize=8)
    ax.tick_params(labelsize=8)
    ax.grid(alpha=0.3)
    ax.axhline(0.0, color="k", lw=0.5, label="_nolegend_")
    ax.set_xlim(0, data.window(s) * 1e3)


def _wrap_math(text: str, width: int) -> str:
    """Wrap at spaces outside $…$ (matplotlib's wrap=True re-parses mathtext per word: slow)."""
    words, buf, inside = [], "", False
    for ch in text:
        if ch == "$":
            inside = not inside
        if ch == " " and not inside:
            words.append(buf)
            buf = ""
        else:
            buf += ch
    words.append(buf)
    lines, line, n = [], [], 0
    for w in words:
        visible = len(w.replace("\\", "")) * (0.6 if "$" in w else 1.0)
        if line and n + visible > width:
            lines.append(" ".join(line))
            line, n = [], 0
        line.append(w)
        n += visible + 1
    lines.append(" ".join(line))
    return "\n".join(lines)


def _caption(fig, text):
    width = int(fig.get_figwidth() * 16)
    fig.text(0.01, 0.004, _wrap_math(text, width), fontsize=7.5, va="bottom", ha="left", color="0.2")


def _describe_scaling(data: FigureData) -> str:
    base = data.train
    if data.scaling == "matched":
        c_hat = base.c_alpha_1 / base.c_1 * data.omega[1] ** base.alpha_1
        return (rf"$c_\alpha$ rescaled with $\alpha$ so that $\kappa\,\omega_1^\alpha = c_\alpha \omega_1^\alpha / c$"
                f" = {c_hat:.3f} for every α (that of α = {base.alpha_1:g}, "
                rf"$c_\alpha$ = {base.c_alpha_1:.3g} N·s$^\alpha$/m)")
    return rf"$c_\alpha$ = {base.c_alpha_1:.3g} N·s$^\alpha$/m for every α"


def figure2(data: FigureData):
    """Figure 2: relations between the eigen amplitudes of the three linear modes."""
    from matplotlib.figure import Figure

    table = modal_table(data.train)
    A = np.array(table["mode_shapes"])
    rigid = A[0]
    fig = Figure(figsize=(10, 4.6), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    x = np.arange(3)
    names = ("pinion\n" r"$\vartheta_1=\theta_{in}$", "intermediate\n" r"$\vartheta_2=\theta_{mid}$",
             "output\n" r"$\vartheta_3=\theta_{out}$")
    lo = min(-0.25, A.min() - 0.2)
    for s, ax in enumerate(axes):
        colours = ["tab:blue" if v >= 0 else "tab:red" for v in A[s]]
        ax.bar(x, A[s], width=0.55, color=colours, alpha=0.75, zorder=2)
        ax.plot(x, A[s], "k-o", ms=4, lw=1, zorder=3, label=r"mode shape $A_k^{(s)}$ (pinion = 1)")
        ax.plot(x, rigid, ls="--", color="0.45", marker="s", ms=4, lw=1, zorder=3,
                label=r"rigid kinematics $(1,\ r_1/r_2,\ r_1r_3/(r_2r_4))$")
        for xi, v in zip(x, A[s]):
            ax.annotate(f"{v:+.4f}", (xi, v), xytext=(9, 4 if v >= 0 else -11), textcoords="offset points",
                        ha="left", fontsize=8)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xticks(x, names, fontsize=8)
        ax.set_xlim(-0.5, 2.75)
        ax.set_ylim(lo, 1.3)
        ax.grid(axis="y", alpha=0.3)
        f, u = table["frequencies_hz"][s], table["u"][s]
        letter = "abc"[s]
        title = (f"({letter}) rigid mode $s = 0$\n$f_0$ = 0 Hz, $u_0$ = 0" if s == 0 else
                 f"({letter}) elastic mode $s = {s}$\n$f_{s}$ = {f:.1f} Hz, $u_{s}$ = {u:.5f}")
        ax.set_title(title, fontsize=10)
        sh = table["strain_energy_share"][s]
        text = ("no strain energy" if sh[0] is None else
                f"strain energy:\nmesh 1 {sh[0]:.1%}, mesh 2 {sh[1]:.1%}")
        ax.text(0.97, 0.97, text, transform=ax.transAxes, fontsize=8, va="top", ha="right")
    axes[0].set_ylabel(r"amplitude ratio $A_k / A_1$ [rad/rad]", fontsize=9)
    fig.legend(handles=axes[0].lines[:2], loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    fig.suptitle("Figure 2 — relations between the eigen amplitudes of the three linear modes "
                 "(corrected (2.10); Table 1 train, base radii)", fontsize=11)
    return fig


def _component_panels(fig, data: FigureData, alphas, panels, highlight=0.5):
    """Stacked panels; each panel = (key in {eta, zeta, xi}, mode s, y label, title). Returns the axes."""
    axes = np.atleast_1d(fig.subplots(len(panels), 1))
    for ax, (key, s, ylabel, title) in zip(axes, panels):
        for al in alphas:
            c = data.curves(s, al)
            y = {"eta": c.eta, "zeta": c.zeta * _w_ref(data, s), "xi": c.xi}[key]
            ax.plot(c.t * 1e3, y, color=_alpha_colour(al), lw=2.2 if al == highlight else 1.1,
                    label=f"α = {al:g}")
        _time_axes(ax, data, s)
        ax.set_ylabel(ylabel, fontsize=9)
        ax.set_title(title, fontsize=10, loc="left")
    return axes


def figure3(data: FigureData):
    """Figure 3: η_1, η_2 and ζ_1 for α = 0.25, 0.5, 0.75 (the paper's panels (a), (b), (c))."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.5, 10), layout="constrained")
    panels = [("eta", 1, r"$\eta_1(t)$ [–]",
               rf"(a) first fractional time component $\eta_1(t)$ — {_mode_label(data, 1)}"),
              ("eta", 2, r"$\eta_2(t)$ [–]", rf"(b) second mode: $\eta_2(t)$ — {_mode_label(data, 2)}"),
              ("zeta", 1, r"$\omega_1\,\zeta_1(t)$ [–]",
               r"(c) first fractional time component $\zeta_1(t)$, scaled by $\omega_1$")]
    axes = _component_panels(fig, data, FIGURE3_ALPHAS, panels)
    axes[0].legend(fontsize=8, loc="upper right", ncol=3)
    fig.suptitle(r"Figure 3 — fractional time components $\eta_1$, $\eta_2$, $\zeta_1$ for α = 0.25, 0.5, 0.75",
                 fontsize=11)
    _caption(fig, r"$\eta_s = L^{-1}[p/(p^2 + \omega_{\alpha s}^2 p^\alpha + \omega_s^2)]$, "
                  r"$\zeta_s = L^{-1}[1/(p^2 + \omega_{\alpha s}^2 p^\alpha + \omega_s^2)]$ "
                  r"(corrected (2.16), (2.17)); "
                  + _describe_scaling(data) + ".")
    fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.96))
    return fig


def figure_mode(data: FigureData, s: int, number: int):
    """Figures 4, 5 (elastic modes s = 1, 2) and 6 (rigid mode s = 0): η_s, ζ_s, ξ_s for eight α."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.5, 10), layout="constrained")
    w = 1 if s == 0 else s
    panels = [("eta", s, rf"$\eta_{s}(t)$ [–]", rf"(a) fractional time component $\eta_{s}(t)$"),
              ("zeta", s, rf"$\omega_{w}\,\zeta_{s}(t)$ [–]",
               rf"(b) fractional time component $\zeta_{s}(t)$, scaled by $\omega_{w}$"),
              ("xi", s, rf"$\xi_{s}(t)\,/\,\xi_{s}(0)$ [–]",
               rf"(c) eigen fractional mode $\xi_{s}(t)$ for $\dot\xi_{s}(0) = \omega_{w}\,\xi_{s}(0)$ (Caputo)")]
    if s == 0:
        axes = _component_panels(fig, data, (0.5,), panels)
        for ax in axes:
            ax.lines[0].set_color("k")
        axes[0].lines[0].set_label("every α in {" + ", ".join(f"{a:g}" for a in FIGURE_ALPHAS) + "}")
        axes[0].set_ylim(0, 1.5)
        axes[0].legend(fontsize=8, loc="lower right")
        axes[1].text(0.02, 0.93, r"$\eta_0 = 1$, $\zeta_0 = t$: the rigid mode has neither stiffness nor a "
                                 "fractional term,\n" r"so $\eta_0$, $\zeta_0$ and $\xi_0$ do not depend on α",
                     transform=axes[1].transAxes, fontsize=9, va="top")
        title = (f"Figure {number} — the paper's third eigen mode is the rigid mode $s = 0$ of the corrected model, "
                 r"$\ddot\xi_0 = \varphi_0^T\tau$")
        cap = ("The paper shows a third oscillating mode. One root of the frequency equation (2.11) — printed or "
               "corrected — is u = 0: free rigid rotation at 0 Hz. The corrected train has two fractional "
               r"oscillators (Figures 4, 5) and this rigid mode, $\xi_0 = \xi_0(0) + \dot\xi_0(0)\,t$, drawn for "
               r"$\dot\xi_0(0) = \omega_1\xi_0(0)$.")
    else:
        axes = _component_panels(fig, data, FIGURE_ALPHAS, panels)
        handles = [ln for ln in axes[0].lines if not ln.get_label().startswith("_")]
        fig.legend(handles=handles, loc="outside right center", fontsize=9, title="fractional\norder")
        ordinal = {1: "first", 2: "second"}[s]
        title = (rf"Figure {number} — {ordinal} eigen fractional mode $\xi_{s}(t)$ with $\eta_{s}(t)$, $\zeta_{s}(t)$;"
                 f" {_mode_label(data, s)}")
        cap = (rf"$\ddot\xi_{s} + \omega_{{\alpha{s}}}^2 D^\alpha\xi_{s} + \omega_{s}^2\xi_{s} = 0$ with the Caputo "
               rf"derivative (element relaxed at t = 0): $\xi_{s} = \xi_{s}(0)(1 - \omega_{s}^2 S_{s}) + "
               rf"\dot\xi_{s}(0)\zeta_{s}$, $S_{s} = \int\zeta_{s}dt$. " + _describe_scaling(data)
               + r". α = 0: undamped, stiffer, offset by the $c_\alpha$ part's memory of $\xi(0)$; α = 1: viscous.")
    fig.suptitle(title, fontsize=11)
    _caption(fig, cap)
    fig.get_layout_engine().set(rect=(0, 0.055, 1, 0.945))
    return fig


def figure7(data: FigureData):
    """Figure 7: surfaces η_1(α,t), η_2(α,t) (top row) and ξ_1(α,t), ξ_2(α,t) (bottom row)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 9.5), layout="constrained")
    for col, s in enumerate((1, 2)):
        for row, (which, zlabel, name) in enumerate(((
                "eta", rf"$\eta_{s}$", rf"$\eta_{s}(\alpha, t)$"),
                ("xi", rf"$\xi_{s}/\xi_{s}(0)$", rf"$\xi_{s}(\alpha, t)\,/\,\xi_{s}(0)$"))):
            ax = fig.add_subplot(2, 2, 1 + col + 2 * row, projection="3d")
            alphas, t, Z = data.surface(s, which)
            T, Al = np.meshgrid(t * 1e3, alphas)
            ax.plot_surface(T, Al, Z, cmap="coolwarm", rcount=min(len(alphas), 60), ccount=min(len(t), 240),
                            linewidth=0, antialiased=True, vmin=-1.3, vmax=1.3)
            ax.set_xlabel("time $t$ [ms]", fontsize=8)
            ax.set_ylabel("fractional order α [–]", fontsize=8)
            ax.set_zlabel(zlabel + " [–]", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.view_init(elev=30, azim=-120)
            ax.set_box_aspect((1.6, 1.0, 0.7))
            letter = "abcd"[col + 2 * row]
            ax.set_title(f"({letter}) {name} — {_mode_label(data, s)}\n"
                         rf"{data.surface_periods:g} periods, $\omega_{s} t$ from 0 to "
                         f"{2 * math.pi * data.surface_periods:.0f}", fontsize=9)
    fig.suptitle(r"Figure 7 — eigen fractional modes $\xi_1(\alpha, t)$, $\xi_2(\alpha, t)$ (bottom) with their "
                 r"time components $\eta_1(\alpha, t)$, $\eta_2(\alpha, t)$ (top)", fontsize=11)
    _caption(fig, r"$\xi_s$ for $\dot\xi_s(0) = \omega_s\,\xi_s(0)$, Caputo; " + _describe_scaling(data) + ".")
    fig.get_layout_engine().set(rect=(0, 0.025, 1, 0.975))
    return fig


def figure_caputo(data: FigureData):
    """Free response of mode 1 from ξ0 = 1, ξ̇0 = 0: Caputo (implemented) vs the paper's RL reading η_1."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 5.6), layout="constrained")
    ax = fig.subplots()
    for al in (0.0, 0.5, 1.0):
        c = data.curves(1, al)
        col = _alpha_colour(al)
        ax.plot(c.t * 1e3, c.xi - c.v_ratio * c.zeta, color=col, lw=1.8,
                label=rf"α = {al:g}, Caputo: $1 - \omega_1^2 S_1$")
        ax.plot(c.t * 1e3, c.eta, color=col, lw=1.1, ls="--", label=rf"α = {al:g}, paper (RL): $\eta_1$")
        if al == 1.0 and c.a ** 2 < 4 * c.b:   # closed form of the damped oscillator (Caputo = ordinary)
            d = c.a / 2
            wd = math.sqrt(c.b - d * d)
            tt = c.t[:: max(1, len(c.t) // 50)]
            ax.plot(tt * 1e3, np.exp(-d * tt) * (np.cos(wd * tt) + d / wd * np.sin(wd * tt)), "o", ms=4,
                    mfc="none", color="k", mew=0.8,
                    label=r"α = 1 closed form $e^{-\delta t}(\cos\omega_d t + \frac{\delta}{\omega_d}\sin\omega_d t)$")
    _time_axes(ax, data, 1)
    ax.set_ylabel(r"$\xi_1(t)\,/\,\xi_1(0)$ [–]", fontsize=9)
    fig.legend(loc="outside right center", fontsize=8)
    fig.suptitle(r"Caputo vs the paper's Riemann–Liouville reading — free mode 1 from $\xi_1(0) = 1$, "
                 r"$\dot\xi_1(0) = 0$", fontsize=11)
    _caption(fig, r"Difference = $\xi_1(0)\,\omega_{\alpha 1}^2\,"
                  r"L^{-1}[p^{\alpha-1}/(p^2 + \omega_{\alpha 1}^2 p^\alpha"
                  r" + \omega_1^2)]$: the RL element is strained at t = 0 from an unstrained past; Caputo = relaxed "
                  "at t = 0. " + _describe_scaling(data) + ".")
    fig.get_layout_engine().set(rect=(0, 0.05, 1, 0.95))
    return fig


def _save_png(fig, path, dpi):
    """Save as PNG, then reduce to an adaptive 256-colour palette (visually lossless for these plots,
    about three times smaller)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    try:
        from PIL import Image
    except ImportError:   # pragma: no cover - Pillow comes with matplotlib
        Path(path).write_bytes(buf.getvalue())
        return
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
            path, format="PNG", optimize=True)


def make_figures(out_dir, train: GearTrain | None = None, *, quick: bool = False, points: int | None = None,
                 dpi: int = 110, scaling: str = "matched", progress: bool = True, only=None) -> list[Path]:
    """Write the PNG figures into `out_dir` and return their paths.

    ``quick`` uses coarse grids (a few seconds); ``points`` sets the time points per curve (default
    600, 150 with ``quick``); ``only`` selects figures by key ("2" … "7", "caputo"); a progress bar
    (stderr) appears when the run takes more than two seconds.
    """
    import matplotlib

    if "inline" not in matplotlib.get_backend().lower():
        matplotlib.use("Agg")
    from tqdm import tqdm

    keys = list(FIGURES) if not only else [str(k).lower().removeprefix("fig") for k in only]
    unknown = [k for k in keys if k not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {', '.join(unknown)}; choose from {', '.join(FIGURES)}")
    if points is None:
        points = 150 if quick else 600
    if points < 10:
        raise ValueError(f"--points must be at least 10, got {points}")
    if dpi < 20 or dpi > 600:
        raise ValueError(f"--dpi must be in [20, 600], got {dpi}")
    data = FigureData(train, scaling=scaling, points=points,
                      surface_alphas=6 if quick else 21, surface_points=40 if quick else 200)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    builders = {"2": lambda: figure2(data), "3": lambda: figure3(data), "4": lambda: figure_mode(data, 1, 4),
                "5": lambda: figure_mode(data, 2, 5), "6": lambda: figure_mode(data, 0, 6),
                "7": lambda: figure7(data), "caputo": lambda: figure_caputo(data)}
    jobs = data.jobs(keys)
    paths = []
    with tqdm(total=len(jobs) + len(keys), desc="fracgear figures", unit="step", delay=2.0,
              disable=not progress, leave=False, file=sys.stderr) as bar:
        for s, al, t in jobs:
            bar.set_postfix_str(f"mode {s}, α = {al:.2f}")
            data.curves(s, al, t)
            bar.update()
        for k in keys:
            bar.set_postfix_str(FILENAMES[k])
            fig = builders[k]()
            path = out / FILENAMES[k]
            _save_png(fig, path, dpi)
            paths.append(path)
            bar.update()
    return paths
