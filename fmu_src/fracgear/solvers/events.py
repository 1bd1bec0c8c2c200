"""Locating the mesh events of `fracgear.solvers.contact` on its event quantities: which quantities a mode
has, how many Taylor terms a bracket piece needs, the dips and roots of a cubic Hermite interpolant, the
scan of a bracket piece's samples and a bracketing root finder (Illinois). Pure functions of floats; the
native FMU's gear_contact.c follows them step for step.
"""
from __future__ import annotations

import math

TAYLOR_REMAINDER = 2.0 ** -60   # the first omitted Taylor term x^(m+1)/(m+1)! (x = ρ·length) at most this
MAX_TERMS = 40                  # Taylor terms at most
SAMPLES = 4                     # sub-intervals of a bracket piece checked for a change of sign or a dip


def mesh_quantities(i: int, side: int, transmits: int, gap: float, bound: bool) -> list[tuple]:
    """The event quantities of mesh i (with backlash, half-clearance `gap`) in its part (side, transmits) of
    a mode, as (row of Q, sign s, offset c, strict): in the mode while s·(q − c) > 0 (strict) or ≥ 0. Rows
    of Q: d_i (i); F_el against the front (2 + 2i) and back (3 + 2i) flank; with the damping bound
    (`bound`) f_d − c·g against them (8 + 2i, 9 + 2i). On flank σ: σ·(d − σ·gap) > 0; transmitting
    σ·F_el ≥ 0 (and with the bound σ·(f_d − c·g) ≤ 0), limited σ·F_el < 0, bounded σ·(f_d − c·g) > 0."""
    if side == 0:                   # −gap ≤ d ≤ gap
        return [(i, -1.0, gap, False), (i, 1.0, -gap, False)]
    sign, j = float(side), 0 if side > 0 else 1
    flank = (i, sign, sign * gap, True)
    if transmits == 2:
        return [flank, (8 + 2 * i + j, sign, 0.0, True)]
    out = [flank, (2 + 2 * i + j, sign if transmits else -sign, 0.0, not transmits)]
    if transmits and bound:
        out.append((8 + 2 * i + j, -sign, 0.0, False))
    return out


def flank_state(q, i: int, gap: float, bound: bool) -> tuple[int, int]:
    """(side, transmits) of mesh i (with backlash) from its event quantities q (the rows of Q as in
    `mesh_quantities`): the flank d_i is beyond (0: none), and whether F_el pushes on it (1), would pull
    (0: limited) or, with the bound, f_d − c·g has the flank's sign (2: bounded)."""
    if q[i] > gap:
        transmits = int(q[2 + 2 * i] >= 0.0)
        return 1, (2 if transmits and bound and q[8 + 2 * i] > 0.0 else transmits)
    if q[i] < -gap:
        transmits = int(q[3 + 2 * i] <= 0.0)
        return -1, (2 if transmits and bound and q[9 + 2 * i] < 0.0 else transmits)
    return 0, 0


def dip(u0: float, u1: float, e0: float, e1: float, margin: float) -> float | None:
    """σ in (0, 1) where the cubic Hermite interpolant of the values u0, u1 ≥ 0 and the slopes e0, e1
    (per unit σ) at σ = 0, 1 comes below `margin`, or None."""
    if e0 >= 0.0 and e1 <= 0.0:        # rises first and falls last: no minimum inside
        return None
    d = u1 - u0
    if min(u0, u1) > 0.25 * max(abs(e0 - d), abs(e1 - d)) + margin:   # |cubic − chord| ≤ σ(1−σ)·max|e − d|
        return None
    c2, c3 = 3.0 * d - 2.0 * e0 - e1, e0 + e1 - 2.0 * d
    # H'(σ) = e0 + 2 c2 σ + 3 c3 σ² = 0
    a, b = 3.0 * c3, 2.0 * c2
    if a == 0.0:
        roots = (-e0 / b,) if b != 0.0 else ()
    else:
        disc = b * b - 4.0 * a * e0
        if disc < 0.0:
            return None
        q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
        roots = (q / a, e0 / q) if q != 0.0 else (0.0,)
    best, where = margin, None
    for s in roots:
        if 0.0 < s < 1.0:
            v = u0 + s * (e0 + s * (c2 + s * c3))
            if v < best:
                best, where = v, s
    return where


def cubic_root(u0: float, u1: float, e0: float, e1: float) -> float:
    """σ in [0, 1] where the cubic Hermite interpolant of the values u0 ≥ 0 ≥ u1 and the slopes e0, e1 at
    σ = 0, 1 crosses zero: four Newton steps from the chord, kept inside [0, 1] (the chord where a step
    leaves it)."""
    chord = u0 / (u0 - u1) if u0 > u1 else 1.0
    d = u1 - u0
    c2, c3 = 3.0 * d - 2.0 * e0 - e1, e0 + e1 - 2.0 * d
    s = chord
    for _ in range(4):
        slope = e0 + s * (2.0 * c2 + 3.0 * s * c3)
        if slope == 0.0:
            return chord
        s -= (u0 + s * (e0 + s * (c2 + s * c3))) / slope
        if not 0.0 <= s <= 1.0:
            return chord
    return s


def taylor_terms(x: float) -> int:
    """Terms m ≥ 1 of the Taylor series of exp(A·t) to keep for ρ·t = x: the first omitted one,
    x^(m+1)/(m+1)!, is at most TAYLOR_REMAINDER (at most MAX_TERMS)."""
    term, m = 1.0, 0
    while m < MAX_TERMS:
        term *= x / (m + 1)
        if term <= TAYLOR_REMAINDER:
            break
        m += 1
    return max(m, 1)



def scan(u, ok, e, state, limit: float, tol: float) -> tuple[float, float] | None:
    """The first exit from the mode of one quantity on [0, 1] before `limit`, as `locate` gives it (None:
    none): u, ok, e its distance to the edge of the mode, whether it is in the mode and its rate (per unit
    of the sample spacing) at the SAMPLES + 1 samples; state(τ) gives (in the mode, distance) anywhere."""
    for j in range(1, SAMPLES + 1):
        a, b = (j - 1) / SAMPLES, j / SAMPLES
        if a >= limit:
            break
        ua = max(u[j - 1], 0.0)
        if not ok[j]:
            return locate(state, a, b, ua, u[j], tol)
        sigma = dip(ua, u[j], e[j - 1], e[j], 0.0)
        if sigma is not None:
            tc = a + sigma / SAMPLES
            inside, uc = state(tc)
            if not inside:
                return locate(state, a, tc, ua, uc, tol)
    return None


def locate(state, a: float, b: float, ga: float, gb: float, tol: float) -> tuple[float, float]:
    """(root, end) of one quantity's distance to the edge of the mode on [a, b] (in the mode at a, not at b;
    ga ≥ 0 ≥ gb the distances there): Illinois down to a bracket of width tol (or adjacent floats), with
    a bisection when two steps did not halve the bracket; the root is the chord's root in the last
    bracket (its error far below tol: the iterations converge superlinearly, so that two
    implementations that round differently find nearly the same root), the end the bracket's end,
    where the mode was found to have changed."""
    fa, fb = ga, gb = max(ga, 0.0), min(gb, 0.0)
    last, slow, width = 0, 0, b - a
    for _ in range(200):
        mid = 0.5 * (a + b)
        if b - a <= tol or not a < mid < b:
            break
        x = mid
        if slow < 2 and ga > 0.0 > gb:
            x = a + (b - a) * (ga / (ga - gb))
            if not a < x < b:
                x = mid
        inside, g = state(x)
        if inside:
            a, fa = x, max(g, 0.0)
            ga = fa
            if last > 0:
                gb *= 0.5
            last = 1
        else:
            b, fb = x, min(g, 0.0)
            gb = fb
            if last < 0:
                ga *= 0.5
            last = -1
        if b - a <= 0.5 * width:
            width, slow = b - a, 0
        else:
            slow += 1
    return (a + (b - a) * (fa / (fa - fb)) if fa > 0.0 > fb else (a if fa == 0.0 else b)), b
