"""The memory solver for the nonlinear mesh: backlash, a stiffness wave, a transmission error.

Mesh i's element acts on the contact deflection g_i, the dead zone of d_i = δ_i − e_i(x_i) (e the
static transmission error at roll position x_i) with the half-clearance b_i/2:
    g = d − b/2 (front flank, d > b/2),  0 (separated),  d + b/2 (back flank, d < −b/2),
and the tooth force is F_i = s_i(x_i)·F_el,i with F_el = c·g + f_d, f_d = cα·D^α g (the kernel of
`kernels.soe_kernel` on g: φ' = −z φ + g', its spring part included), limited so that it never pulls the
flanks together: F = 0 when F_el has the wrong sign for the flank (the element relaxing faster than the
teeth separate, as in Modelica's ElastoBacklash). With `damping_bound_i` (backlash only) f_d is bounded
by c·g in magnitude, F_el = c·g + clip(f_d, −|c·g|, |c·g|), as ElastoBacklash bounds its damper: the
lower clip is the force limit, the upper one the bounded mode (F = 2·s·c·g, left where f_d − c·g changes
sign); φ follows g' as without the bound. The element's memory (φ) keeps evolving with g' = 0 while the
teeth are apart: it relaxes with its own rates, and a new contact meets what is left of it
(docs/model.md, "Mesh nonlinearity"). A mesh with backlash 0 is the linear two-sided mesh, unbounded.

Between events (a flank opens or closes, the force limit or the damping bound engages or releases, a
stiffness level changes) the system is linear with constant coefficients: a mode, advanced exactly with
the matrix exponential of its generator over internal pieces of h/2^level (a ladder of propagators per
mode and step size, the deeper levels squared up from the deepest). A piece is checked through the event
quantities, which are linear in the state (the rows `Q`): a change of sign at its end, or a dip of their
cubic Hermite interpolant (values and rates at both ends) towards zero inside, splits it in halves, down
to a bracket piece short enough for the Taylor series of its generator; there each event is located by a
bracketing root finder (Illinois) on the series to `event_tolerance`, the state is taken there from the
series and the rest of the piece goes on in the new mode. With backlash the pieces are at most
1/`PIECES_PER_PERIOD` of the fastest natural period of the mode, so that a separation and a new strike
within one communication step are seen. The transmission error enters as a known displacement, cubic in
time over each internal step (its value and rate at the start, the value and rate of e at the roll
position predicted for the end), which is third order in the internal step for the force (its viscous
part sees the rate).
"""
from __future__ import annotations

import math

import numpy as np

from ..model.mesh import TWO_PI
from .base import HUGE, mesh_values
from .contact_system import BRACKET_REACH, MAX_LEVEL, PIECES_PER_PERIOD, ContactSystem
from .energy import dissipates
from .events import SAMPLES, cubic_root, dip, flank_state, scan
from .losses import STUCK
from .settings import EVENT_TOLERANCE, STEPS_PER_MESH_CYCLE, TOLERANCE

MAX_BRACKET_EVENTS = 16     # events located in one bracket piece at most (then it ends in its mode)





class ContactStepper(ContactSystem):
    """The memory solver with backlash, a mesh-stiffness wave, a transmission error and the losses.

    Augmented state y = (e (ne), θ_r, ω_r, off (2), off' (2), off'' (2), off''' (2), f, τ (3), g0 (2), 1):
    e = (δ, v, φ) as in `MemoryStepper`, θ_r and ω_r the rigid coordinates (θ = u0 θ_r + W δ), off the
    transmission error, off' off'' its derivatives, off''' (held) its third derivative over the internal
    step, f = u0ᵀτ/m_r the rigid acceleration of the torques (to one rounding), g0 the contact deflection
    at t = 0 (where the kernel's slow part is measured from). A mode is (side, transmits, stiffness level)
    per mesh, transmits 0 (apart or force limited), 1 (F = s·F_el) or 2 (damping bound: F = 2·s·c·g), and
    the states of the shafts (`losses`: +1, −1 moving, 0 stuck, 2 free); with an efficiency a mesh without
    backlash has the sign of its force as its side. The propagators are cached per (mode, level k, step
    size), with the 9-digit rounding rule of `MemoryStepper._propagator`. energy_dissipated comes from the
    balance of the work account (`MemoryCore`), the change of energy_stored and its jumps at mode changes;
    with a transmission error, which does work all the time, from the heat flow's integral over the pieces,
    kept beside the propagators (exact per piece).
    """

    MAX_PIECES = 65536  # internal steps per step at most (beyond: refused; the native FMU's GEAR_MAX_PIECES)

    def __init__(self, train, *, tolerance: float = TOLERANCE.default,
                 event_tolerance: float = EVENT_TOLERANCE.default,
                 steps_per_mesh_cycle: int = STEPS_PER_MESH_CYCLE.default, theta0=(0, 0, 0), omega0=(0, 0, 0),
                 quasi_static_tau=None) -> None:
        super().__init__(train, tolerance=tolerance, event_tolerance=event_tolerance,
                         steps_per_mesh_cycle=steps_per_mesh_cycle, theta0=theta0, omega0=omega0,
                         quasi_static_tau=quasi_static_tau)
        y = np.zeros(self.na)
        y[0:2] = self.delta_initial
        y[2:4] = mesh_values(self.G, self.omega_initial)
        y[self.THR] = self.theta_in_initial - self.W[0] @ self.delta_initial
        y[self.OMR] = self.rigid_mode @ (self.mass * self.omega_initial) / self.rigid_mass
        x = self._positions(y)
        y[self.OFF:self.OFF + 2] = [m.error(xi) for m, xi in zip(self.excitations, x)]
        d = y[0:2] - y[self.OFF:self.OFF + 2]
        y[self.G0:self.G0 + 2] = np.where(self.two_sided, d, np.sign(d) * np.maximum(np.abs(d) - self.half_gap, 0.0))
        y[-1] = 1.0
        self.y = y
        self.has_ste = any(m.has_ste for m in self.excitations)
        self._excited = [m for m in self.excitations if m.varies or m.has_ste]   # roll-indexed excitation
        self._bottoms = {}             # h -> its key, bracket level and level of the natural period
        self._ra = None                # R·y of the current mode and state (None: to be computed)
        self._ynew = np.empty_like(y)  # the state at the end of a piece (swapped with y when accepted)
        # energy_dissipated: with a transmission error (which does work on the train all the time) the heat
        # flow's integral over the pieces; else the balance of the held torques' work, the change of stored
        # energy and the stored energy's jumps at mode changes (the stiffness wave's work), to rounding the same
        self._balance = not self.has_ste
        self.dissipated = 0.0          # J: the heat-flow integral since t = 0 (with a transmission error)
        self._jumps = 0.0              # J: the stored energy's jumps at mode changes (without one)
        self._dissipative = dissipates(self.kernels, train.c_alphas) or self.losses.lossy or any(self.bound)
        # the element is relaxed at t = 0: its force is the spring part c·g0, so the flank with g0 ≠ 0 transmits
        g0 = y[self.G0:self.G0 + 2]
        meshes = tuple(((1 if g0[i] >= 0 or not self.losses.signed[i] else -1) if self.two_sided[i] else
                        (1 if g0[i] > 0 else (-1 if g0[i] < 0 else 0)), int(self.two_sided[i] or g0[i] != 0),
                        m.level(x[i])) for i, m in enumerate(self.excitations))
        self.mode = (*meshes, self.losses.initial_states(self.omega_initial))
        self.events = 0                # mesh events located so far (diagnostics)
        self._stored0 = self._stored(self.mode)
        self._write_outputs((self._output_rows(self.mode)[:6] @ y).tolist()
                            + [m.factors[level] * c * g if transmits else 0.0 for m, c, g, (_, transmits, level)
                               in zip(self.excitations, train.stiffnesses, g0, self.mode[:2])])

















    # --- events ----------------------------------------------------------------------------
    def _positions(self, y):
        """Roll positions x of both meshes (cycles)."""
        return [m.position(self.rigid_mode[m.shaft] * y[self.THR] + self.W[m.shaft] @ y[0:2])
                for m in self.excitations]

    def _mode_from(self, q, mode):
        """The mode of event quantities q (the rows of the current mode's Q·y; a sequence of floats) after
        `mode`: per mesh (side, transmits, stiffness level), then the shaft states."""
        out = []
        for i, m in enumerate(self.excitations):
            if self._sides[i]:
                side, transmits = mode[i][0], 1
                if self.losses.signed[i] and side * q[2 + 2 * i] + self._sign_floor[i] < 0.0:
                    side = -side
            else:
                side, transmits = flank_state(q, i, self._gaps[i], self.bound[i])
            level = m.level(m.position(q[6 + i])) if m.varies else 0
            out.append((side, transmits, level))
        shafts = list(mode[2])
        for j, k in enumerate(self.losses.frictional):
            row = self.SHAFT + 3 * j
            shafts[k] = self.losses.classify(shafts[k], q[row], q[row + 1], q[row + 2])
        return (*out, tuple(shafts))

    @staticmethod
    def _zone(m, x, level):
        """(lo, hi): the roll positions between which the stiffness level stays `level` around x."""
        n = math.floor(x)
        return (n, n + m.double) if level else (n + m.double, n + 1.0)

    def _suspect(self, data, ra, rb, dt) -> bool:
        """Whether an event quantity, in the mode at both ends of a piece of dt, may leave it inside: its
        cubic Hermite interpolant comes within a margin of leaving, (ω·dt)²/32 of its variation over the
        piece (about the interpolant's error for oscillations of the mode's frequency ω)."""
        wl = data.omega * dt
        scale = wl * wl / 32.0
        nq = self.nq
        for k, s, c, _ in data.quantities:
            u0, u1 = max(s * (ra[k] - c), 0.0), s * (rb[k] - c)
            e0, e1 = s * dt * ra[nq + k], s * dt * rb[nq + k]
            if dip(u0, u1, e0, e1, scale * (abs(u1 - u0) + abs(e0) + abs(e1))) is not None:
                return True
        for i, m in enumerate(self.excitations):
            if m.varies:
                for u0, u1, e0, e1 in self._zone_edges(i, m, ra, rb, dt):
                    u0, u1 = max(u0, 0.0), max(u1, 0.0)
                    if dip(u0, u1, e0, e1, scale * (abs(u1 - u0) + abs(e0) + abs(e1))) is not None:
                        return True
        return False

    def _zone_edges(self, i, m, ra, rb, dt):
        """The distances of mesh i's roll position to the lower and the upper edge of its stiffness zone,
        as (at the start, at the end, rate·dt at the start, at the end) of a piece of dt (ra, rb: R·y at
        both ends); positive inside."""
        g, nq = m.teeth / TWO_PI, self.nq
        xa, xb = m.position(ra[6 + i]), m.position(rb[6 + i])
        ea, eb = dt * g * ra[nq + 6 + i], dt * g * rb[nq + 6 + i]
        lo, hi = self._zone(m, xa, self.mode[i][2])
        return (xa - lo, xb - lo, ea, eb), (hi - xa, hi - xb, -ea, -eb)

    def _first_exit(self, data, C, length):
        """(root, end) in (0, 1] of the first event on the series (C = Q·Kᵀ, the event quantities'
        coefficients), by `events.locate` to event_tolerance/length: the state is taken at the root, its new
        mode classified at the end of the root finder's bracket (events closer than event_tolerance, such as
        the force and the flank at α = 0, change the mode together; a force that starts from 0 at a contact
        has its sign there); None: the mode holds over the whole length."""
        M1 = C.shape[1]
        coefficients = C[:, ::-1].tolist()               # highest power first

        def value(tau, k):
            """q_k(τ) (Horner)."""
            out = 0.0
            for a in coefficients[k]:
                out = out * tau + a
            return out

        samples = (C @ self._values_at[:M1]).T.tolist()  # q at the samples
        rates = (C @ self._rates_at[:M1]).tolist()       # dq/dτ at the samples
        exits = []
        for k, s, c, strict in data.quantities:
            def state(tau, k=k, s=s, c=c, strict=strict):
                u = s * (value(tau, k) - c)
                return (u > 0.0 if strict else u >= 0.0), u

            u = [s * (v[k] - c) for v in samples]
            ok = [(x > 0.0 if strict else x >= 0.0) for x in u]
            e = [s * r / SAMPLES for r in rates[k]]
            exits.append(scan(u, ok, e, state, min(exits, default=(2.0, 2.0))[0], self.event_tolerance / length))
            exits = [t for t in exits if t is not None]
        for i, m in enumerate(self.excitations):
            if not m.varies:
                continue
            level, g = self.mode[i][2], m.teeth / TWO_PI
            lo, hi = self._zone(m, m.position(samples[0][6 + i]), level)

            def state(tau, i=i, m=m, level=level, lo=lo, hi=hi):
                x = m.position(value(tau, 6 + i))
                return m.level(x) == level, min(x - lo, hi - x)

            u, ok, e = [], [], []
            for j, v in enumerate(samples):
                x = m.position(v[6 + i])
                ok.append(m.level(x) == level)
                u.append(max(min(x - lo, hi - x), 0.0) if ok[-1] else min(x - lo, hi - x))
                rate = g * rates[6 + i][j] / SAMPLES
                e.append(rate if x - lo < hi - x else -rate)
            exits.append(scan(u, ok, e, state, min(exits, default=(2.0, 2.0))[0], self.event_tolerance / length))
            exits = [t for t in exits if t is not None]
        return min(exits) if exits else None

    def _start_level(self, h):
        """Internal steps 2^level per step: a stiffness zone or 1/steps_per_mesh_cycle of a cycle at most."""
        level = 0
        y = self.y
        for m in self._excited:
            limit = min(0.5 * m.zone(), 1.0 / self.steps_per_mesh_cycle)
            speed = abs(self.rigid_mode[m.shaft] * y[self.OMR] + self.W[m.shaft] @ y[2:4]) \
                + abs(self.rigid_mode[m.shaft] * y[self.FA]) * h
            advance = m.teeth * speed * h / (2 * math.pi)
            if advance > limit:
                level = max(level, math.ceil(math.log2(advance / limit)))
        return min(level, MAX_LEVEL)

    def _aim_error(self, y, dt, E):
        """Make off a cubic in time over the piece dt (E: the piece's propagator rows): its value (continuous)
        and its rate e'(x)·ẋ now, the value and the rate of e at the roll position where the piece ends
        (the cubic Hermite interpolant in time of those four; off', off'' and off''' (held) set). The end
        is the piece's own propagation, twice: with the transmission error as last aimed, then as aimed
        (the error's feedback on δ and v over the piece)."""
        THR, OMR = self.THR, self.OMR
        for _ in range(2):
            ahead = (E[self._aim_rows] @ y).tolist()     # δ, v, θ_r, ω_r at the end
            for i, m in enumerate(self.excitations):
                if m.has_ste:
                    u, (w0, w1) = self._u0[m.shaft], self._W[m.shaft]
                    theta = u * y[THR] + (w0 * y[0] + w1 * y[1])
                    omega = u * y[OMR] + (w0 * y[2] + w1 * y[3])
                    end = m.position(u * ahead[4] + (w0 * ahead[0] + w1 * ahead[1]))
                    rate = m.error_slope(m.position(theta)) * m.teeth * omega / TWO_PI
                    gap = m.error(end) - y[self.OFF + i] - rate * dt           # value left to off'' and off'''
                    turn = (m.error_slope(end) * m.teeth * (u * ahead[5] + (w0 * ahead[2] + w1 * ahead[3]))
                            / TWO_PI - rate)                              # rate left to off'' and off'''
                    jerk = (6.0 * turn * dt - 12.0 * gap) / (dt * dt * dt)
                    y[self.RATE + i] = rate
                    y[self.CURV + i] = turn / dt - 0.5 * jerk * dt
                    y[self.JERK + i] = jerk

    # --- stepping --------------------------------------------------------------------------
    def _levels(self, h, rate) -> int:
        """The least level at which pieces of h/2^level are at most 1/rate long."""
        level = 0
        while level < 63 and math.ldexp(h, -level) * rate > 1.0:
            level += 1
        return level

    def _step_levels(self, h):
        """(key, bracket level, pieces' level for the natural period) of a step size h (cached)."""
        got = self._bottoms.get(h)
        if got is None:
            if len(self._bottoms) > 4 * self.LADDERS:
                self._bottoms.clear()
            key = float(f"{h:.9g}")
            bottom = min(self._levels(key, self.rho / BRACKET_REACH), MAX_LEVEL) if self.events_possible else 0
            got = self._bottoms[h] = (key, bottom, self._levels(h, self._worst_rate))
        return got

    def _new_torques(self, t):
        """Take the torques t (list of 3) into the state; a stuck shaft may break away under them."""
        if t != self._work_tau:
            self._commit_work(self.theta.tolist(), t)
        self._tau = t
        self.y[self.FA] = self._rigid_acceleration(*t)
        self.y[self.TAU:self.TAU + 3] = t
        self._huge_load = not sum(map(abs, t)) < HUGE
        self._ra = None
        if STUCK in self.mode[2] and not self._huge_load:
            mode = self._mode_from((self._mode_data(self.mode).Q @ self.y).tolist(), self.mode)
            if mode != self.mode:
                self.events += 1
                self._enter(mode)

    def _stored(self, mode) -> float:
        """energy_stored of the state now in `mode`."""
        y = self.y
        return float(y @ self._mode_data(mode).stored @ y)

    def _enter(self, mode) -> None:
        """Take `mode` at the state now; without a transmission error the change of stored energy that the
        change of mode makes at a fixed state (a stiffness switch: the wave's work) is kept apart from
        energy_dissipated."""
        if mode != self.mode:
            # the form of energy_stored depends on each mesh's side and stiffness level only
            if self._balance and (mode[0][0::2], mode[1][0::2]) != (self.mode[0][0::2], self.mode[1][0::2]):
                self._jumps += self._stored(mode) - self._stored(self.mode)
            self.mode = mode

    def _advance(self, h, tau):
        t = tau.tolist()
        before = None
        if t != self._tau:
            # the torques' part of the state, back if the step is refused (a refused step changes nothing)
            before = (self._tau, self.y[self.FA:self.TAU + 3].copy(), self._huge_load, self.mode, self.events,
                      self._work_state(), self._jumps)
            self._new_torques(t)
        try:
            level, key = self._plan(h)
        except ValueError:
            if before is not None:
                self._tau, self.y[self.FA:self.TAU + 3], self._huge_load, self.mode, self.events, work, \
                    self._jumps = before
                self._set_work_state(work)
                self._ra = None
            raise
        if self._huge_load or self._huge_state:
            with np.errstate(over="ignore", invalid="ignore"):
                self._plain_piece(h, key)
                self._end_step()
        else:
            for _ in range(1 << level):
                self._piece(h, key, level)
            self._end_step()

    def _end_step(self):
        """The outputs of the state now, and whether they are near the float range."""
        self._write_outputs((self._output_rows(self.mode) @ self.y).tolist())
        size = list(map(abs, self.outputs.tolist()))
        self._huge_state = not (max(size) < HUGE and sum(size) < math.inf)    # (NaN: not below)

    def _plan(self, h) -> tuple[int, float]:
        """(level of the step's internal steps, key of h), the bracket level set; ValueError for a step that
        needs more than MAX_PIECES internal steps."""
        huge = self._huge_load or self._huge_state
        # expected overflow near the float range (see MemoryStepper._advance): one piece, no events
        level = 0 if huge else self._start_level(h)
        pieces = level if huge else max(level, self._step_levels(h)[2])
        if pieces > level and (1 << pieces) > self.MAX_PIECES:
            raise ValueError(f"step size h = {h!r} s: with backlash or a Coulomb-type friction an internal step is "
                             f"at most 1/{PIECES_PER_PERIOD} of the fastest natural period "
                             f"({PIECES_PER_PERIOD / self._worst_rate:.3g} s), which would need {1 << pieces} "
                             f"internal steps; valid: at most {self.MAX_PIECES}, i.e. steps of about "
                             f"{h * self.MAX_PIECES / (1 << pieces):.3g} s or less")
        if (1 << level) > self.MAX_PIECES:
            raise ValueError(f"step size h = {h!r} s: at this speed the stiffness wave or transmission error would "
                             f"need {1 << level} internal steps (steps_per_mesh_cycle = {self.steps_per_mesh_cycle} "
                             f"per mesh cycle); valid: at most {self.MAX_PIECES}, i.e. steps of about "
                             f"{h * self.MAX_PIECES / (1 << level):.3g} s or less")
        key, self._bottom, _ = self._step_levels(h)
        return level, key

    def _propagate(self, data, key, level, h):
        """The end of a piece of h/2^level in the current mode into self._ynew (the rows of the ladder,
        corrected to first order when h is off the 9-digit grid: E·(y + (h − key)/2^level·A·y))."""
        y, ynew, n = self.y, self._ynew, self.nprop
        E = self._ladder(self.mode, key, level)
        if h == key:
            np.dot(E, y, out=ynew[:n])
        else:
            np.dot(E, y + math.ldexp(h - key, -level) * (data.A @ y), out=ynew[:n])
        ynew[n:] = y[n:]

    def _heat(self, data, key, level, h) -> float:
        """∫ heat flow over the piece of h/2^level from y to self._ynew (exact for h on the 9-digit grid, the
        rest to first order)."""
        if data.heat is None or self._balance:
            return 0.0
        y = self.y
        out = float(y @ (self._integral(self.mode, key, level) @ y))
        if h != key:
            ynew = self._ynew
            out += math.ldexp(h - key, -level) * float(ynew @ (data.heat @ ynew))
        return max(out, 0.0) if data.passive else out      # ≥ 0 exactly in a passive mode: a negative one is rounding

    def _accept(self, mode, heat):
        self._ynew, self.y = self.y, self._ynew
        self._enter(mode)
        self.dissipated += heat

    def _plain_piece(self, h, key):
        """The whole step as one piece, the mode classified at its end (states near the float range)."""
        data = self._mode_data(self.mode)
        if self.has_ste:
            self._aim_error(self.y, h, self._ladder(self.mode, key, 0))
        self._propagate(data, key, 0, h)
        mode = self._mode_from((data.Q @ self._ynew).tolist(), self.mode)
        if mode != self.mode:
            self.events += 1
        self._accept(mode, self._heat(data, key, 0, h))
        self._ra = None

    def _piece(self, h, key, level):
        """Advance by h/2^level: in halves where the mode's natural period asks for shorter pieces, or where
        an event quantity leaves the mode at the end or may dip out of it inside (down to the bracket level,
        where the events are located)."""
        data = self._mode_data(self.mode)
        dt = math.ldexp(h, -level)
        if dt * data.rate > 1.0 and level < MAX_LEVEL:
            self._piece(h, key, level + 1)
            self._piece(h, key, level + 1)
            return
        if self.has_ste:
            self._aim_error(self.y, dt, self._ladder(self.mode, key, level))
            self._ra = None
        ra = self._ra
        if ra is None:
            ra = self._ra = (data.R @ self.y).tolist()
        self._propagate(data, key, level, h)
        rb = (data.R @ self._ynew).tolist()
        mode = self._mode_from(rb, self.mode)
        if not math.isfinite(rb[0]) or (mode == self.mode and not self._suspect(data, ra, rb, dt)):
            same = mode == self.mode
            self._accept(mode, self._heat(data, key, level, h))
            self._ra = rb if same else None
        elif level < self._bottom:
            if mode == self.mode:       # a dip suspected: halves
                self._piece(h, key, level + 1)
                self._piece(h, key, level + 1)
            else:
                self._jump(h, key, level, self._crossing(data, ra, rb, dt))
        else:
            self._bracket(dt)

    def _crossing(self, data, ra, rb, dt):
        """σ in [0, 1]: where, on their cubic Hermite interpolants, the first of the event quantities that
        have left the mode by the end of the piece leaves it."""
        best, nq = 1.0, self.nq
        for k, s, c, strict in data.quantities:
            u1 = s * (rb[k] - c)
            if u1 < 0.0 or (strict and u1 == 0.0):
                best = min(best, cubic_root(max(s * (ra[k] - c), 0.0), u1, s * dt * ra[nq + k], s * dt * rb[nq + k]))
        for i, m in enumerate(self.excitations):
            if m.varies:
                lower, upper = self._zone_edges(i, m, ra, rb, dt)
                if upper[1] <= 0.0:         # at or past the upper edge (the zone is [lo, hi))
                    best = min(best, cubic_root(max(upper[0], 0.0), *upper[1:]))
                elif lower[1] < 0.0:
                    best = min(best, cubic_root(max(lower[0], 0.0), *lower[1:]))
        return best

    def _jump(self, h, key, level, sigma):
        """The piece h/2^level covered by pieces of the ladder with the bracket piece of the estimated
        event (at σ of the piece) first at the bracket level: the dyadic pieces before it (largest first),
        it, the dyadic pieces after it (each checked as any piece)."""
        k = self._bottom - level
        n = 1 << k
        j = min(int(sigma * n), n - 1)
        for i in range(k - 1, -1, -1):
            if j >> i & 1:
                self._piece(h, key, level + k - i)
        self._piece(h, key, level + k)
        r = j + 1
        while r < n:
            low = r & -r
            self._piece(h, key, level + k + 1 - low.bit_length())
            r += low

    def _bracket(self, length):
        """A bracket piece of `length` from the current state: each event located on the Taylor series of its
        mode, the state taken at the event from the series, the rest of the piece in the new mode."""
        done = 0.0
        for count in range(MAX_BRACKET_EVENTS + 1):
            rest = length - done
            if rest <= 0.0:             # the last event at the end of the piece
                return
            data = self._mode_data(self.mode)
            K = self._series(data.A, self.y, rest)
            C = data.Q @ K.T
            hit = self._first_exit(data, C, rest) if count < MAX_BRACKET_EVENTS else None
            root, end = (1.0, 1.0) if hit is None else hit
            if not self._balance:
                self.dissipated += self._series_heat(data, K, rest, root)
            if hit is None:
                np.dot(np.ones(K.shape[0]), K, out=self.y)
                mode = self._mode_from((data.Q @ self.y).tolist(), self.mode)
            else:
                mode = self._mode_from((C @ np.power(end, self._exponents[:K.shape[0]])).tolist(), self.mode)
                np.dot(np.power(root, self._exponents[:K.shape[0]]), K, out=self.y)
            if mode != self.mode:
                self.events += 1
            self._enter(mode)
            self._ra = None
            if hit is None:
                return
            done += root * rest

    def _write_outputs(self, v):
        """The outputs from v = (θ_in, ω (3), δ (2), F (2)), a list."""
        self._set_outputs(v[0], v[1:4], v[4:6], v[6:8])

    def energy(self) -> list[float]:
        data, y = self._mode_data(self.mode), self.y
        with np.errstate(over="ignore", invalid="ignore"):   # inf/nan for states near the float range
            heat, stored = 0.0 if data.heat is None else float(y @ data.heat @ y), float(y @ data.stored @ y)
            if not self._balance:
                return [heat, self.dissipated, stored]
            if not self._dissipative:
                return [heat, 0.0, stored]
            return [heat, self._work_done(self.theta.tolist()) - (stored - self._stored0) + self._jumps, stored]

    def _contacts(self, force: list[float]) -> list[int]:
        """Per mesh: 1 front flank transmitting (bounded or not), 0 separated (or force limited), −1 back flank."""
        return [(1 if f >= 0 else -1) if two else (side if transmits else 0)
                for two, f, (side, transmits, _) in zip(self.two_sided, force, self.mode[:2])]

    def _quasi_static_deflection(self, tau: np.ndarray) -> np.ndarray:
        """The deflection of the quasi-static state of torques tau on top of theta0: the static force
        (with the losses at the initial speeds) through the flank it loads, at the stiffness and
        transmission error of the initial roll positions."""
        F = self.losses.quasi_static_forces(self.train, tau, self.omega_initial) if self.losses.lossy \
            else self.static_map @ tau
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
                "mode": np.array([v for m in self.mode for v in m], dtype=float), "events": self.events,
                "dissipated": self.dissipated,
                "work": np.array([*self._work_state(), self._stored0, self._jumps])}

    def _restore(self, m):
        self.y[:self.TAU] = m["y"]
        self.y[self.G0:self.G0 + 2] = m["g0"]
        v = [int(x) for x in m["mode"]]
        self.mode = (tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]))
        self.events = int(m["events"])
        self.dissipated = float(m["dissipated"])
        self._set_work_state(m["work"][:7])
        self._stored0, self._jumps = float(m["work"][7]), float(m["work"][8])
        self._tau = None                # the torques' slots are set again at the next step
        self._ra = None
        self._huge_state = not np.abs(self.y).max() < HUGE
