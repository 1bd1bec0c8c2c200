/* The nonlinear mesh and the losses: backlash with contact loss and a force limit, a rectangular
 * mesh-stiffness wave, a static transmission error, the mesh efficiencies and the bearing losses,
 * stepped by the memory solver with events, and the energy account. A port of
 * fracgear.solvers.contact.ContactStepper (docs/model.md, "Mesh nonlinearity", "Losses and the energy
 * account"), step for step the same algorithm, so that the pieces and the events are the same. Uses
 * gear_linalg.c, gear_mesh.c (the excitation) and gear_core.c (geometry, kernels, initial state, the
 * lossy gears), beside gear_linear.c:
 *
 * Augmented state y = (e (ne), theta_r, omega_r, off (2), off' (2), off'' (2), off''' (2), f, tau (3),
 * g0 (2), 1): e = (delta, v, phi_1, phi_2) as in gear_linear.c, theta_r and omega_r the rigid coordinates
 * (theta = u0 theta_r + W delta), off the transmission error, off', off'' its derivatives, off''' (held)
 * its third derivative over the internal step (a cubic aimed at the value and rate of the transmission
 * error at the predicted end), f = u0' tau / m_r the rigid acceleration of the torques (to one rounding),
 * g0 the contact deflection at t = 0. A mode is (side, transmits, stiffness level) per mesh, transmits 0
 * (apart or the force limited), 1 (F = s F_el) or 2 (the damping bound: F = 2 s c g), and the state of
 * each shaft (+1, -1 moving, 0 stuck, 2 free: without a Coulomb-type friction); a mesh without backlash
 * on which an efficiency acts has the sign of its force as its side. Every loss is a torque on a shaft:
 * the gears' friction while they receive power, the bearings' viscous and Coulomb drag; a stuck shaft's
 * net torque is held at 0 (fracgear.solvers.losses). Within a mode the system is linear, d/dt y =
 * A(mode) y, and a piece of h/2^level advances exactly with exp(A key/2^level) (key = h rounded to 9
 * digits; off the grid the piece is corrected to first order, E (y + (h - key)/2^level A y)), kept per
 * (mode, key) for the levels in use (GEAR_LADDERS, least recently used replaced), the levels above the
 * bracket level squared up from it. A step makes 2^L0 pieces (L0: the start level from the roll
 * advance); a piece is split in halves where the mode's natural period asks for shorter pieces
 * (GEAR_PIECES_PER_PERIOD per period, with backlash or a Coulomb-type friction) or where an event
 * quantity (the rows Q of the mode) changes sign at its end or its cubic Hermite interpolant dips out of
 * the mode inside, down to the bracket level (rho length <= GEAR_BRACKET_REACH); there the events are
 * located by the Illinois method on the Taylor series of the mode's generator, the state taken from the
 * series and the rest of the piece goes on in the new mode.
 *
 * The energy: energy_stored = y' S y and heat_flow = y' H y with the quadratic forms S, H of the mode.
 * energy_dissipated without a transmission error is the balance of the held torques' work, the change
 * of energy_stored and the jumps of energy_stored at mode changes (the stiffness wave's work:
 * ContactStepper.energy); with one, which does work on the train all the time, the heat flow's
 * integral, exact per piece: y0' X y0 with X = int_0^L e^{A't} H
 * e^{At} dt, kept per level beside the propagators (the Taylor series of the integral at the bracket
 * level and deeper, X(2L) = X(L) + E(L)' X(L) E(L) above it; where no events are possible doubled up from
 * the level of the series with its propagator squared), in a bracket piece the series' integral. The
 * propagators and integrals with at most a third of their entries nonzero (the modes where a mesh is
 * apart) are applied by their nonzero entries (Packed), with the same sums as the dense product.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "gear_constants.h"
#include "gear_contact.h"
#include "gear_linalg.h"

#define MESH_MODES 324     /* mesh parts of a mode: codes 0 .. 323 (mode_code) */
#define N_MODES (MESH_MODES * 64)   /* times 4^3 shaft states */
#define N_TERMS (GEAR_MAX_TERMS + 1)
#define NQ_MAX 21          /* event quantities at most: 8, 4 more with a damping bound, 3 per frictional shaft */
#define N_QUANTITIES 16    /* event quantities of a mode at most: 3 per mesh, 2 signed, 2 per frictional shaft */
#define FREE 2             /* shaft states besides the directions of motion +1, -1 (fracgear.solvers.losses) */
#define STUCK 0

static const double INVERSE_FACTORIALS[N_TERMS] = GEAR_INVERSE_FACTORIALS;

/* per mesh: side (1 front flank, 0 apart, -1 back flank), transmits (0 limited or apart, 1, 2 bounded),
 * stiffness level (0/1); per shaft its state (+1, -1, STUCK, FREE) */
typedef struct {
    int v[2][3];
    int shaft[3];
} Mode;

/* the rows of y -> y(t + h/2^level) for e, theta_r, omega_r, off, off' and off'' (PROP(c) x na), kept
 * transposed (na x PROP(c) row-major: column j of the rows contiguous) for gear_axpy_matvec; and the
 * heat-flow integrals of the pieces (na x na, row-major) */
/* a matrix kept transposed (cols x rows row-major) by its nonzero entries, column by column (column j:
 * the entries start[j] .. start[j + 1] - 1, rows ascending), when it has few: the propagators and the
 * heat-flow integrals of the modes where a mesh is apart are sparse (both apart: the kernel states only
 * relax, 1% of the entries; one apart: 25% of X, 24% of E). y += A x over the nonzero entries (sparse_matvec)
 * adds the products to each y[i] in the order of gear_axpy_matvec (ascending columns, each sum started at
 * 0): the same result for finite x (a zero product added changes no sum) at a fraction of the work and
 * of the memory read, which bounds these products (the propagators and integrals in use, 210 kB per mode
 * and level, do not stay in the cache) */
typedef struct {
    int state;         /* 0: not made for the matrix now there; 1: dense (use the matrix); 2: these entries */
    int cap;           /* entries allocated */
    int *start, *row;
    double *val;
} Packed;

typedef struct {       /* per (mode, key) the levels in use */
    int mode;          /* mode code (mode_code); -1: empty */
    double key;
    unsigned long used;
    int valid[GEAR_MAX_LEVEL + 1], xvalid[GEAR_MAX_LEVEL + 1];
    double *E[GEAR_MAX_LEVEL + 1];   /* kept allocated when the ladder is reused */
    double *X[GEAR_MAX_LEVEL + 1];   /* kept transposed (X' X y0 for quadratic) */
    Packed ep[GEAR_MAX_LEVEL + 1], xp[GEAR_MAX_LEVEL + 1];   /* E and X by their nonzero entries */
} Ladder;

/* an event quantity of a mode: in the mode while s (q[row] - c) > 0 (strict) or >= 0 */
typedef struct {
    int row;
    double s, c;
    int strict;
} Quantity;

typedef struct {       /* what a mode's pieces need (ContactStepper._mode_data) */
    int *start, *col;  /* the generator A in compressed rows: row i has the entries start[i] .. start[i + 1] - 1 */
    double *val;       /*   with their columns in ascending order */
    double *QT;        /* na x nq: the event quantities Q of the mode (its break-away rows), transposed */
    double *RT;        /* na x 2 nq: Q and Q A (the event quantities and their rates), transposed */
    double *S;         /* na x na: energy_stored = y' S y */
    double *H;         /* na x na: heat_flow = y' H y; NULL: nothing dissipates in the mode */
    double *HT;        /* H transposed (quadratic), NULL with H */
    int nh;            /* the rows of H with a nonzero entry (the kernel states' diagonal, a few rows) */
    int *hrow, *hstart, *hcol;   /* H's nonzero rows hrow[r] with the entries hstart[r] .. hstart[r + 1] - 1 */
    double *hval;      /*   (columns ascending): H K of a bracket piece's series (series_heat) */
    int passive;       /* no force limit or damping bound acts: the heat flow is >= 0 in the mode */
    double omega;      /* rad/s: the fastest undamped natural frequency (0 without backlash or friction) */
    double rate;       /* pieces per second at least */
    int nq;
    Quantity q[N_QUANTITIES];
} ModeData;

typedef struct {
    GearStepper base;  /* first: the interface (gear_core.h) */
    GearExcitation ex[2];
    double half_gap[2];
    int two_sided[2];  /* backlash 0: the linear two-sided mesh */
    int bound[2];      /* the damping bound (damping_bound_i with backlash) */
    int nq;            /* event quantities, the rows of Q: 8 (12 with a damping bound), 3 per frictional shaft */
    int shaft_rows;    /* the first of the frictional shafts' rows (ContactStepper.SHAFT) */
    int any_ste, backlash, friction, events_possible;
    int ne, na;        /* na = ne + 17 */
    double event_tolerance;
    int steps_per_mesh_cycle;
    GearSimd simd;     /* the products' vector instructions (the core's) */
    /* the train (copies of the core's) */
    double u0[3], W[3][2], mass[3], m_r, G[3][2];
    double H[2][2];    /* G' M^-1 G */
    double MinvGT[2][3];
    double stiff_hf[2];   /* c + ca (spring + sum w): the element's stiffness at high frequency */
    double c_el[2], ca_el[2], spring[2], dashpot[2];   /* the elements: c, c_alpha, the kernel's spring, dashpot */
    /* the losses (fracgear.solvers.losses.Losses) */
    double viscous[3], coulomb[3];
    GearLossyGear gears[4];
    int ngears;
    int frictional[3], nfrictional;   /* the shafts with a Coulomb-type friction, ascending */
    int signed_mesh[2];  /* an efficiency acts on the mesh: a two-sided one carries the sign of its force */
    double sign_floor[2];  /* N: GEAR_SIGN_FLOOR c_i, the hysteresis of that sign (its force passes -side floor) */
    int lossy;         /* a frictional shaft or a viscous bearing loss */
    double rho;        /* spectral bound of the generators (the Taylor series of the bracket pieces) */
    double worst_rate; /* pieces per second at least with every flank transmitting at the stiffer level */
    int phi0[2], nphi[2];   /* the kernel states of mesh i: y[phi0[i] .. phi0[i] + nphi[i] - 1] */
    double *rates;     /* the kernel rates, in the order of y[4 .. ne - 1] */
    double *weights;   /* the kernel weights, in the same order */
    double *fel;       /* 4 x na: F_el of mesh i against the front (row 2 i) or back (2 i + 1) flank */
    double *dbl;       /* 4 x na: 2 c g likewise, the force of the bounded mode */
    double *Q;         /* nq x na: event quantities d_1, d_2, F_el (the rows of fel), the drivers' angles, with a
                        * damping bound F_el - 2 c g = f_d - c g (the rows of fel - dbl), per frictional shaft
                        * omega_k (its break-away rows are the mode's own) */
    double *A, *B, *E; /* na x na scratch: a generator, a scaled copy, its exponential */
    double *T1, *T2;   /* na x na scratch of the heat-flow integrals */
    double *rows;      /* 8 x na scratch: the force rows F (2), the lossless torques (3), the losses D (3) */
    double *K;         /* N_TERMS x na: the Taylor series of a bracket piece */
    double *KH;        /* 2 N_TERMS x na: scratch of its heat-flow integral (series_heat) */
    double *Cq;        /* NQ_MAX x N_TERMS: its event quantities' coefficients */
    double *z, *z2;    /* na: scratch */
    Ladder ladders[GEAR_LADDERS];
    ModeData **modes;  /* N_MODES, each made when first needed */
    unsigned long clock;
    /* the dynamic state; ynew: scratch of a piece; backup: y at the start of a step */
    double *y, *ynew, *backup;
    Mode mode;
    double dissipated; /* J: the heat-flow integral since t = 0 (with a transmission error) */
    int balance;       /* no transmission error: energy_dissipated by the balance */
    int dissipative;   /* an element dissipates, a loss or a damping bound acts (else energy_dissipated 0) */
    double jumps;      /* J: the jumps of energy_stored at mode changes (balance) */
    double stored0;    /* J: energy_stored at t = 0 */
    GearWork work;     /* the work of the held torques (balance) */
    int tau_valid;     /* the torque slots hold the torques of the last step (else new torques next step) */
    double ra[2 * NQ_MAX];   /* R y of the current mode and state when ra_valid */
    int ra_valid;
    int huge_state;    /* the outputs reached GEAR_HUGE: one piece per step, no events */
    /* the last step size (0: none yet), its 9-digit key, the level of pieces for the natural period and the
     * bracket level (ContactStepper._step_levels) */
    double step_h, step_key;
    int step_cap, step_bottom;
} GearContact;

#define THR(c) ((c)->ne)
#define OMR(c) ((c)->ne + 1)
#define OFF(c) ((c)->ne + 2)
#define RATE(c) ((c)->ne + 4)
#define CURV(c) ((c)->ne + 6)
#define JERK(c) ((c)->ne + 8)
#define FA(c) ((c)->ne + 10)
#define TAU(c) ((c)->ne + 11)
#define G0(c) ((c)->ne + 14)
#define PROP(c) ((c)->ne + 8)   /* the propagated rows: e, theta_r, omega_r, off, off', off'' */

/* ---- memory ---------------------------------------------------------------------------------- */
#define N_ARRAYS 19   /* rates, weights, fel, dbl, Q, A, B, E, T1, T2, rows, K, KH, Cq, z, z2, y, ynew, backup */

static void mode_data_free(ModeData *md)
{
    if (!md)
        return;
    free(md->start);
    free(md->col);
    free(md->val);
    free(md->QT);
    free(md->RT);
    free(md->S);
    free(md->H);
    free(md->HT);
    free(md->hrow);
    free(md->hstart);
    free(md->hcol);
    free(md->hval);
    free(md);
}

/* the stepper with its caches and arrays (destroy of the interface) */
static void contact_free(GearStepper *s)
{
    GearContact *c = (GearContact *)s;
    double **const arrays[N_ARRAYS] = {&c->rates, &c->weights, &c->fel, &c->dbl, &c->Q, &c->A, &c->B, &c->E,
                                       &c->T1, &c->T2, &c->rows, &c->K, &c->KH, &c->Cq, &c->z, &c->z2, &c->y, &c->ynew,
                                       &c->backup};
    int i, k;
    for (i = 0; i < GEAR_LADDERS; i++)
        for (k = 0; k <= GEAR_MAX_LEVEL; k++) {
            free(c->ladders[i].E[k]);
            free(c->ladders[i].X[k]);
            free(c->ladders[i].ep[k].start);
            free(c->ladders[i].ep[k].row);
            free(c->ladders[i].ep[k].val);
            free(c->ladders[i].xp[k].start);
            free(c->ladders[i].xp[k].row);
            free(c->ladders[i].xp[k].val);
        }
    if (c->modes)
        for (i = 0; i < N_MODES; i++)
            mode_data_free(c->modes[i]);
    free(c->modes);
    gear_free_arrays(N_ARRAYS, arrays);
    free(c);
}

/* ---- the system ------------------------------------------------------------------------------ */
/* W[shaft] . (x0, x1) */
static double driver(const GearContact *c, int shaft, double x0, double x1)
{
    return c->W[shaft][0] * x0 + c->W[shaft][1] * x1;
}

/* the force row of mesh i in `mode` (unit stiffness factor): F_el of its flank, 2 c g when bounded */
static const double *force_row(const GearContact *c, const Mode *mode, int i)
{
    return (mode->v[i][1] == 2 ? c->dbl : c->fel) + (size_t)(2 * i + (mode->v[i][0] > 0 ? 0 : 1)) * c->na;
}

/* the transmitted forces F = s F_el (2 s c g bounded) of the flank in `mode` (0 where the mesh does not
 * transmit) */
static void forces(const GearContact *c, const Mode *mode, const double *y, double F[2])
{
    int i;
    for (i = 0; i < 2; i++) {
        const double *row = force_row(c, mode, i);
        const double s = c->ex[i].factors[mode->v[i][2]];
        double sum = 0.0;
        int k;
        if (mode->v[i][1])
            for (k = 0; k < c->na; k++)
                sum += s * row[k] * y[k];
        F[i] = sum;
    }
}

/* the shaft speed omega_k = u0_k omega_r + W_k v as a row of y (na) */
static void speed_row(const GearContact *c, int k, double *row)
{
    memset(row, 0, sizeof(double) * (size_t)c->na);
    row[2] = c->W[k][0];
    row[3] = c->W[k][1];
    row[OMR(c)] = c->u0[k];
}

/* the sign of each tooth force in `mode` (0: none transmitted; ContactStepper._force_signs) */
static void force_signs(const Mode *mode, int signs[2])
{
    int i;
    for (i = 0; i < 2; i++)
        signs[i] = mode->v[i][1] ? mode->v[i][0] : 0;
}

/* into c->rows: the force rows F (rows 0, 1: the factor times force_row, 0 where not transmitting), the
 * lossless torques tau - G F (rows 2 .. 4) and, with the losses, the loss and holding torques D (rows
 * 5 .. 7: the net torques are tau - G F + D, a stuck shaft's net 0; Losses.torques) of `mode` */
static void shaft_rows(GearContact *c, const Mode *mode)
{
    const int na = c->na;
    double *F = c->rows, *ideal = c->rows + 2 * (size_t)na, *D = c->rows + 5 * (size_t)na, *om = c->z2;
    int signs[2], i, k, j;
    for (i = 0; i < 2; i++) {
        const double *row = force_row(c, mode, i);
        const double s = c->ex[i].factors[mode->v[i][2]];
        for (j = 0; j < na; j++)
            F[(size_t)i * na + j] = mode->v[i][1] ? s * row[j] : 0.0;
    }
    for (k = 0; k < 3; k++)
        for (j = 0; j < na; j++)
            ideal[(size_t)k * na + j] = (j == TAU(c) + k ? 1.0 : 0.0)
                                        - (c->G[k][0] * F[j] + c->G[k][1] * F[(size_t)na + j]);
    if (!c->lossy)
        return;
    force_signs(mode, signs);
    for (k = 0; k < 3; k++) {
        double *d = D + (size_t)k * na;
        const int state = mode->shaft[k];
        speed_row(c, k, om);
        for (j = 0; j < na; j++)
            d[j] = -c->viscous[k] * om[j];
        if (state == STUCK)
            for (j = 0; j < na; j++)
                d[j] = -ideal[(size_t)k * na + j];
        else if (state != FREE)
            d[na - 1] -= state * c->coulomb[k] * 1.0;
    }
    for (i = 0; i < c->ngears; i++) {
        const GearLossyGear *g = &c->gears[i];
        const int state = mode->shaft[g->shaft];
        if (state != STUCK && state != FREE && gear_gear_active(g, state, signs[g->mesh])) {
            const double f = g->loss * c->G[g->shaft][g->mesh];
            for (j = 0; j < na; j++)
                D[(size_t)g->shaft * na + j] += f * F[(size_t)g->mesh * na + j];
        }
    }
}

/* d/dt y = A y in `mode` (rows of the constant slots are 0); A is na x na; uses c->rows */
static void generator(GearContact *c, const Mode *mode, double *A)
{
    const int na = c->na;
    int i, k, j;
    memset(A, 0, sizeof(double) * (size_t)na * na);
    A[2] = A[(size_t)na + 3] = 1.0;   /* delta' = v */
    for (i = 0; i < 2; i++) {
        if (!mode->v[i][1])
            continue;
        {
            const double *row = force_row(c, mode, i);
            const double s = c->ex[i].factors[mode->v[i][2]];
            for (j = 0; j < 2; j++)   /* v' = -H F + (M^-1 G)' tau */
                for (k = 0; k < na; k++)
                    A[(size_t)(2 + j) * na + k] += -c->H[j][i] * (s * row[k]);
        }
    }
    for (j = 0; j < 2; j++)
        for (k = 0; k < 3; k++)
            A[(size_t)(2 + j) * na + TAU(c) + k] += c->MinvGT[j][k];
    for (i = 0; i < 2; i++)
        for (k = c->phi0[i]; k < c->phi0[i] + c->nphi[i]; k++) {
            A[(size_t)k * na + k] = -c->rates[k - 4];
            if (mode->v[i][0] != 0) {   /* the element follows g' = v - off' while a flank touches */
                A[(size_t)k * na + 2 + i] = 1.0;
                A[(size_t)k * na + RATE(c) + i] = -1.0;
            }
        }
    A[(size_t)THR(c) * na + OMR(c)] = 1.0;   /* theta_r' = omega_r, omega_r' = f (+ the losses' share) */
    A[(size_t)OMR(c) * na + FA(c)] = 1.0;
    if (c->lossy) {
        const double *ideal = c->rows + 2 * (size_t)na, *D = c->rows + 5 * (size_t)na;
        const int stuck = mode->shaft[0] == STUCK || mode->shaft[1] == STUCK || mode->shaft[2] == STUCK;
        shaft_rows(c, mode);
        for (j = 0; j < 2; j++)   /* v' += (M^-1 G)' D */
            for (k = 0; k < na; k++)
                A[(size_t)(2 + j) * na + k] += c->MinvGT[j][0] * D[k] + c->MinvGT[j][1] * D[(size_t)na + k]
                                               + c->MinvGT[j][2] * D[2 * (size_t)na + k];
        for (k = 0; k < na; k++) {
            if (stuck) {   /* omega_r' = u0' (net torques) / m_r: 0 to the bit with every shaft stuck */
                A[(size_t)OMR(c) * na + k] = (c->u0[0] * (ideal[k] + D[k])
                                              + c->u0[1] * (ideal[(size_t)na + k] + D[(size_t)na + k])
                                              + c->u0[2] * (ideal[2 * (size_t)na + k] + D[2 * (size_t)na + k]))
                                             / c->m_r;
            } else {
                A[(size_t)OMR(c) * na + k] += (c->u0[0] * D[k] + c->u0[1] * D[(size_t)na + k]
                                               + c->u0[2] * D[2 * (size_t)na + k]) / c->m_r;
            }
        }
    }
    for (i = 0; i < 2; i++) {   /* off' = off', off'' = off'', off''' = off''' (held) */
        A[(size_t)(OFF(c) + i) * na + RATE(c) + i] = 1.0;
        A[(size_t)(RATE(c) + i) * na + CURV(c) + i] = 1.0;
        A[(size_t)(CURV(c) + i) * na + JERK(c) + i] = 1.0;
    }
}

static int shaft_code(int state)
{
    return state == FREE ? 3 : state + 1;
}

static int mode_code(const Mode *mode)
{
    const int (*v)[3] = mode->v;
    return ((v[0][0] + 1) * 6 + v[0][1] * 2 + v[0][2]) + 18 * ((v[1][0] + 1) * 6 + v[1][1] * 2 + v[1][2])
           + MESH_MODES * (shaft_code(mode->shaft[0]) + 4 * shaft_code(mode->shaft[1])
                           + 16 * shaft_code(mode->shaft[2]));
}

/* the ladder of (code, key), made (reusing the least recently used one) when missing */
static Ladder *ladder(GearContact *c, int code, double key)
{
    Ladder *victim = NULL;
    int i;
    for (i = 0; i < GEAR_LADDERS; i++) {
        Ladder *l = &c->ladders[i];
        if (l->mode == code && l->key == key) {
            l->used = ++c->clock;
            return l;
        }
        if (!victim || l->used < victim->used)
            victim = l;
    }
    victim->mode = code;
    victim->key = key;
    victim->used = ++c->clock;
    memset(victim->valid, 0, sizeof victim->valid);
    memset(victim->xvalid, 0, sizeof victim->xvalid);
    return victim;
}

/* the matrix AT (cols x rows, kept transposed) by its nonzero entries in p when at most a third of them
 * are nonzero (made once per matrix: p->state 0 when it changed); NULL: use AT (dense, or out of memory) */
static const Packed *packed(Packed *p, int rows, int cols, const double *AT)
{
    if (p->state == 0) {
        const size_t n = (size_t)rows * cols;
        size_t k;
        int nnz = 0, i, j;
        p->state = 1;
        for (k = 0; k < n; k++)
            nnz += AT[k] != 0.0;
        if ((size_t)nnz * 3 > n)
            return NULL;
        if (!p->start && !(p->start = (int *)malloc(sizeof(int) * (size_t)(cols + 1))))
            return NULL;
        if (nnz > p->cap) {
            int *row = (int *)realloc(p->row, sizeof(int) * (size_t)(nnz ? nnz : 1));
            double *val;
            if (row)
                p->row = row;
            val = row ? (double *)realloc(p->val, sizeof(double) * (size_t)(nnz ? nnz : 1)) : NULL;
            if (!val)
                return NULL;
            p->val = val;
            p->cap = nnz;
        }
        nnz = 0;
        for (j = 0; j < cols; j++) {
            const double *a = AT + (size_t)j * rows;
            p->start[j] = nnz;
            for (i = 0; i < rows; i++)
                if (a[i] != 0.0) {
                    p->row[nnz] = i;
                    p->val[nnz++] = a[i];
                }
        }
        p->start[cols] = nnz;
        p->state = 2;
    }
    return p->state == 2 ? p : NULL;
}

/* y += A x over the nonzero entries of p (cols columns): each y[i] gets its products in ascending columns,
 * as gear_axpy_matvec adds them */
static void sparse_matvec(const Packed *p, int cols, const double *x, double *y)
{
    int j, q;
    for (j = 0; j < cols; j++) {
        const double xj = x[j];
        for (q = p->start[j]; q < p->start[j + 1]; q++)
            y[p->row[q]] = y[p->row[q]] + p->val[q] * xj;
    }
}

/* q = Q x (nq values, the event quantities of the mode of md) */
static void event_values(const GearContact *c, const ModeData *md, const double *x, double q[NQ_MAX])
{
    memset(q, 0, sizeof(double) * (size_t)c->nq);
    gear_axpy_matvec(c->simd, c->nq, c->na, md->QT, x, q);
}

/* r = R x (2 nq values: the event quantities and their rates in the mode of md) */
static void event_rows(const GearContact *c, const ModeData *md, const double *x, double r[2 * NQ_MAX])
{
    memset(r, 0, sizeof(double) * (size_t)(2 * c->nq));
    gear_axpy_matvec(c->simd, 2 * c->nq, c->na, md->RT, x, r);
}

/* out = s A x for the mode of md (its compressed rows, each summed over its columns in ascending order) */
static void apply_generator(const GearContact *c, const ModeData *md, double s, const double *x, double *out)
{
    int i, k;
    for (i = 0; i < c->na; i++) {
        double acc = 0.0;
        for (k = md->start[i]; k < md->start[i + 1]; k++)
            acc += (md->val[k] * s) * x[md->col[k]];
        out[i] = acc;
    }
}

/* the Taylor terms to keep for rho t = x (events.taylor_terms) */
static int taylor_terms(double x)
{
    double term = 1.0;
    int m = 0;
    while (m < GEAR_MAX_TERMS) {
        term *= x / (m + 1);
        if (term <= GEAR_TAYLOR_REMAINDER)
            break;
        m++;
    }
    return m > 1 ? m : 1;
}

/* the fastest undamped natural frequency (rad/s) of the elastic train with mesh stiffnesses k: the
 * largest eigenvalue of H diag(k) in closed form (ContactStepper._frequency) */
static double frequency(const GearContact *c, const double k[2])
{
    const double a = c->H[0][0] * k[0], d = c->H[1][1] * k[1], half = 0.5 * (a - d);
    const double lam = 0.5 * (a + d) + sqrt(half * half + (c->H[0][1] * k[1]) * (c->H[1][0] * k[0]));
    return lam > 0.0 ? sqrt(lam) : 0.0;
}

/* the natural frequency (rad/s) of the elastic train whose meshes have the stiffness factors s (0: not
 * transmitting), each element with its storage stiffness at it, c + ca (spring + sum w w^2/(w^2 + z^2)):
 * four fixed-point steps from the static stiffness; a mesh in the bounded mode (doubled) 2 c
 * (ContactStepper._natural) */
static double natural(const GearContact *c, const double s[2], const int doubled[2])
{
    double k[2], w;
    int it, i, j;
    for (i = 0; i < 2; i++)
        k[i] = doubled[i] ? s[i] * (2.0 * c->c_el[i]) : s[i] * (c->c_el[i] + c->ca_el[i] * c->spring[i]);
    w = frequency(c, k);
    for (it = 0; it < 4; it++) {
        const double w2 = w * w;
        for (i = 0; i < 2; i++) {
            double sum = 0.0;
            if (doubled[i]) {
                k[i] = s[i] * (2.0 * c->c_el[i]);
                continue;
            }
            for (j = c->phi0[i]; j < c->phi0[i] + c->nphi[i]; j++)
                sum += c->weights[j - 4] * w2 / (w2 + c->rates[j - 4] * c->rates[j - 4]);
            k[i] = s[i] * (c->c_el[i] + c->ca_el[i] * (c->spring[i] + sum));
        }
        w = frequency(c, k);
    }
    return w;
}

/* the event quantities of mesh i (with backlash) in its part (side, transmits) of a mode, into q (2 or 3;
 * their number): rows of Q d_i (i), F_el against the front (2 + 2 i) and back (3 + 2 i) flank, with the
 * damping bound f_d - c g against them (8 + 2 i, 9 + 2 i); on flank sigma: sigma (d - sigma b/2) > 0,
 * transmitting sigma F_el >= 0 (with the bound also sigma (f_d - c g) <= 0), limited sigma F_el < 0,
 * bounded sigma (f_d - c g) > 0 (events.mesh_quantities) */
static int mesh_quantities(int i, int side, int transmits, double gap, int bound, Quantity *q)
{
    const double sign = side;
    const int j = side > 0 ? 0 : 1;
    if (side == 0) {   /* -b/2 <= d <= b/2 */
        q[0] = (Quantity){i, -1.0, gap, 0};
        q[1] = (Quantity){i, 1.0, -gap, 0};
        return 2;
    }
    q[0] = (Quantity){i, sign, sign * gap, 1};
    if (transmits == 2) {
        q[1] = (Quantity){8 + 2 * i + j, sign, 0.0, 1};
        return 2;
    }
    q[1] = (Quantity){2 + 2 * i + j, transmits ? sign : -sign, 0.0, !transmits};
    if (transmits && bound) {
        q[2] = (Quantity){8 + 2 * i + j, -sign, 0.0, 0};
        return 3;
    }
    return 2;
}

/* S += w (a b' + b a')/2, the form y -> w (a.y)(b.y) (fracgear.solvers.energy.add_symmetric) */
static void add_symmetric(int n, double *S, const double *a, const double *b, double w)
{
    int i, j;
    for (i = 0; i < n; i++)   /* S += P, then S += P', P = (a b') (w/2) */
        for (j = 0; j < n; j++)
            S[(size_t)i * n + j] += a[i] * b[j] * (0.5 * w);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            S[(size_t)i * n + j] += a[j] * b[i] * (0.5 * w);
}

/* S and H of `mode` (ContactStepper._energy_forms): the kinetic energy, the elements on their contact
 * deflection (their kernel states following g' while a flank touches), where the force limit or the
 * damping bound acts (F - s F_el) g', the bearings' and the gears' friction -D_k omega_k on each shaft not
 * stuck; H is all 0 when nothing dissipates (then *heat = 0). Uses c->rows, c->z, c->z2 and c->B. */
static void energy_forms(GearContact *c, const Mode *mode, double *S, double *H, int *heat)
{
    const int na = c->na;
    double *g = c->z, *rate = c->z2, *d = c->B, *aux = c->B + na;
    int i, j, k;
    memset(S, 0, sizeof(double) * (size_t)na * na);
    memset(H, 0, sizeof(double) * (size_t)na * na);
    S[(size_t)OMR(c) * na + OMR(c)] += 0.5 * c->m_r;   /* 1/2 m_r omega_r^2 + 1/2 v' (W'MW) v */
    for (i = 0; i < 2; i++)
        for (j = 0; j < 2; j++) {
            const double wmw = c->W[0][i] * (c->mass[0] * c->W[0][j]) + c->W[1][i] * (c->mass[1] * c->W[1][j])
                               + c->W[2][i] * (c->mass[2] * c->W[2][j]);
            S[(size_t)(2 + i) * na + 2 + j] += 0.5 * wmw;
        }
    for (i = 0; i < 2; i++) {   /* the elements (fracgear.solvers.energy.add_element) */
        const int side = mode->v[i][0], transmits = mode->v[i][1];
        const double factor = c->ex[i].factors[mode->v[i][2]];
        memset(g, 0, sizeof(double) * (size_t)na);
        memset(rate, 0, sizeof(double) * (size_t)na);
        if (side != 0) {
            g[i] = 1.0;
            g[OFF(c) + i] = -1.0;
            g[na - 1] = -(side * c->half_gap[i]);
            rate[2 + i] = 1.0;
            rate[RATE(c) + i] = -1.0;
        }
        for (k = 0; k < na; k++)
            d[k] = g[k] - (k == G0(c) + i ? 1.0 : 0.0);
        add_symmetric(na, S, g, g, 0.5 * factor * c->c_el[i]);
        add_symmetric(na, S, d, d, 0.5 * factor * c->ca_el[i] * c->spring[i]);
        add_symmetric(na, H, rate, rate, factor * c->ca_el[i] * c->dashpot[i]);
        for (k = c->phi0[i]; k < c->phi0[i] + c->nphi[i]; k++) {
            S[(size_t)k * na + k] += 0.5 * factor * c->ca_el[i] * c->weights[k - 4];
            H[(size_t)k * na + k] += factor * c->ca_el[i] * c->weights[k - 4] * c->rates[k - 4];
        }
        if (side != 0 && transmits != 1) {   /* (F - s F_el) g' */
            const int jf = side > 0 ? 0 : 1;
            const double *fe = c->fel + (size_t)(2 * i + jf) * na, *db = c->dbl + (size_t)(2 * i + jf) * na;
            for (k = 0; k < na; k++)
                aux[k] = factor * ((transmits == 2 ? db[k] : 0.0) - fe[k]);
            add_symmetric(na, H, aux, rate, 1.0);
        }
    }
    if (c->lossy) {
        const double *D = c->rows + 5 * (size_t)na;
        shaft_rows(c, mode);
        for (k = 0; k < 3; k++)
            if (mode->shaft[k] != STUCK) {
                for (j = 0; j < na; j++)
                    aux[j] = -D[(size_t)k * na + j];
                speed_row(c, k, rate);
                add_symmetric(na, H, aux, rate, 1.0);
            }
    }
    *heat = 0;
    for (k = 0; k < na * na && !*heat; k++)
        *heat = H[k] != 0.0;
}

/* the event rows of `mode` into Q (nq x na): the shared rows of c->Q with the break-away rows N0 - C(+) and
 * -N0 - C(-) of each frictional shaft (ContactStepper._event_rows, Losses.breakaway; uses c->rows, c->z2) */
static void mode_event_rows(GearContact *c, const Mode *mode, double *Q)
{
    const int na = c->na;
    const double *F = c->rows, *ideal = c->rows + 2 * (size_t)na;
    int signs[2], j, s, i, k;
    memcpy(Q, c->Q, sizeof(double) * (size_t)c->nq * na);
    if (!c->nfrictional)
        return;
    shaft_rows(c, mode);
    force_signs(mode, signs);
    for (j = 0; j < c->nfrictional; j++) {
        const int sh = c->frictional[j];
        double *om = c->z2;
        speed_row(c, sh, om);
        for (s = 0; s < 2; s++) {
            const int sigma = s == 0 ? 1 : -1;
            double *row = Q + (size_t)(c->shaft_rows + 3 * j + 1 + s) * na;
            for (k = 0; k < na; k++) {   /* sigma N0 - C(sigma), N0 = ideal_k - b_k omega_k */
                double C = c->coulomb[sh] * (k == na - 1 ? 1.0 : 0.0);
                for (i = 0; i < c->ngears; i++) {
                    const GearLossyGear *g = &c->gears[i];
                    if (g->shaft == sh && gear_gear_active(g, sigma, signs[g->mesh]))
                        C = C + g->loss * fabs(c->G[sh][g->mesh]) * signs[g->mesh] * F[(size_t)g->mesh * na + k];
                }
                row[k] = sigma * (ideal[(size_t)sh * na + k] - c->viscous[sh] * om[k]) - C;
            }
        }
    }
}

/* the generator in compressed rows, event rows, natural frequency, event quantities and energy forms of
 * `mode` (ContactStepper._mode_data); NULL when out of memory */
static ModeData *mode_data(GearContact *c, const Mode *mode)
{
    const int code = mode_code(mode), na = c->na, nq = c->nq;
    ModeData *md = c->modes[code];
    int i, j, k, nnz, heat;
    if (md)
        return md;
    if (!(md = (ModeData *)calloc(1, sizeof(ModeData))))
        return NULL;
    generator(c, mode, c->A);
    nnz = 0;
    for (k = 0; k < na * na; k++)
        nnz += c->A[k] != 0.0;
    md->start = (int *)malloc(sizeof(int) * (size_t)(na + 1));
    md->col = (int *)malloc(sizeof(int) * (size_t)(nnz ? nnz : 1));
    md->val = (double *)malloc(sizeof(double) * (size_t)(nnz ? nnz : 1));
    md->QT = (double *)malloc(sizeof(double) * (size_t)nq * na);
    md->RT = (double *)malloc(sizeof(double) * (size_t)(2 * nq) * na);
    md->S = (double *)malloc(sizeof(double) * (size_t)na * na);
    md->H = (double *)malloc(sizeof(double) * (size_t)na * na);
    if (!md->start || !md->col || !md->val || !md->QT || !md->RT || !md->S || !md->H) {
        mode_data_free(md);
        return NULL;
    }
    nnz = 0;
    for (i = 0; i < na; i++) {
        md->start[i] = nnz;
        for (j = 0; j < na; j++)
            if (c->A[(size_t)i * na + j] != 0.0) {
                md->col[nnz] = j;
                md->val[nnz++] = c->A[(size_t)i * na + j];
            }
    }
    md->start[na] = nnz;
    mode_event_rows(c, mode, c->E);   /* Q of the mode into E (nq x na) */
    for (j = 0; j < na; j++)    /* column j: Q[:, j], then (Q A)[:, j], each sum over the rows of A in order */
        for (i = 0; i < nq; i++) {
            double s = 0.0;
            for (k = 0; k < na; k++)
                s += c->E[(size_t)i * na + k] * c->A[(size_t)k * na + j];
            md->QT[(size_t)j * nq + i] = c->E[(size_t)i * na + j];
            md->RT[(size_t)j * (2 * nq) + i] = c->E[(size_t)i * na + j];
            md->RT[(size_t)j * (2 * nq) + nq + i] = s;
        }
    md->omega = 0.0;
    if (c->backlash || c->friction) {
        double factor[2];
        int doubled[2];
        for (i = 0; i < 2; i++) {
            factor[i] = mode->v[i][1] ? c->ex[i].factors[mode->v[i][2]] : 0.0;
            doubled[i] = mode->v[i][1] == 2;
        }
        md->omega = natural(c, factor, doubled);
    }
    md->rate = GEAR_PIECES_PER_PERIOD * md->omega / GEAR_TWO_PI;
    md->passive = 1;
    for (i = 0; i < 2; i++)
        if (mode->v[i][0] != 0 && mode->v[i][1] != 1)
            md->passive = 0;
    md->nq = 0;
    for (i = 0; i < 2; i++)
        if (!c->two_sided[i])
            md->nq += mesh_quantities(i, mode->v[i][0], mode->v[i][1], c->half_gap[i], c->bound[i], md->q + md->nq);
    for (i = 0; i < 2; i++)   /* a signed two-sided mesh: the force keeps its sign (side F + floor >= 0) */
        if (c->two_sided[i] && c->signed_mesh[i])
            md->q[md->nq++] = (Quantity){2 + 2 * i, (double)mode->v[i][0], -mode->v[i][0] * c->sign_floor[i], 0};
    for (j = 0; j < c->nfrictional; j++) {   /* stuck: both break-away rows <= 0; moving: state omega_k > 0 */
        const int row = c->shaft_rows + 3 * j, state = mode->shaft[c->frictional[j]];
        if (state == STUCK) {
            md->q[md->nq++] = (Quantity){row + 1, -1.0, 0.0, 0};
            md->q[md->nq++] = (Quantity){row + 2, -1.0, 0.0, 0};
        } else {
            md->q[md->nq++] = (Quantity){row, (double)state, 0.0, 1};
        }
    }
    energy_forms(c, mode, md->S, md->H, &heat);
    if (!heat) {
        free(md->H);
        md->H = NULL;
    } else if (!(md->HT = (double *)malloc(sizeof(double) * (size_t)na * na))) {
        mode_data_free(md);
        return NULL;
    } else {
        for (i = 0; i < na; i++)
            for (j = 0; j < na; j++)
                md->HT[(size_t)j * na + i] = md->H[(size_t)i * na + j];
        nnz = 0;
        md->nh = 0;
        for (i = 0; i < na; i++) {
            int any = 0;
            for (j = 0; j < na; j++)
                any |= md->H[(size_t)i * na + j] != 0.0;
            md->nh += any;
            for (j = 0; j < na; j++)
                nnz += md->H[(size_t)i * na + j] != 0.0;
        }
        md->hrow = (int *)malloc(sizeof(int) * (size_t)md->nh);
        md->hstart = (int *)malloc(sizeof(int) * (size_t)(md->nh + 1));
        md->hcol = (int *)malloc(sizeof(int) * (size_t)nnz);
        md->hval = (double *)malloc(sizeof(double) * (size_t)nnz);
        if (!md->hrow || !md->hstart || !md->hcol || !md->hval) {
            mode_data_free(md);
            return NULL;
        }
        nnz = 0;
        k = 0;
        for (i = 0; i < na; i++) {
            const int first = nnz;
            for (j = 0; j < na; j++)
                if (md->H[(size_t)i * na + j] != 0.0) {
                    md->hcol[nnz] = j;
                    md->hval[nnz++] = md->H[(size_t)i * na + j];
                }
            if (nnz > first) {
                md->hrow[k] = i;
                md->hstart[k++] = first;
            }
        }
        md->hstart[k] = nnz;
    }
    c->modes[code] = md;
    return md;
}

/* the least level at which pieces of h/2^level are at most 1/rate long (ContactStepper._levels) */
static int levels(double h, double rate)
{
    int level = 0;
    while (level < 63 && ldexp(h, -level) * rate > 1.0)
        level++;
    return level;
}

/* ---- propagators and heat-flow integrals ----------------------------------------------------- */
/* level `level` of ladder l by the matrix exponential; 0, or -1 when out of memory */
static int fill_expm(GearContact *c, Ladder *l, const Mode *mode, double key, int level)
{
    const int na = c->na, rows = PROP(c);
    const size_t nn = (size_t)na * na;
    const double dt = ldexp(key, -level);
    size_t k;
    int i, j;
    if (!l->E[level] && !(l->E[level] = (double *)malloc(sizeof(double) * (size_t)rows * na)))
        return -1;
    generator(c, mode, c->A);
    for (k = 0; k < nn; k++)
        c->B[k] = c->A[k] * dt;
    if (gear_expm(na, c->B, c->E) != 0)
        return -1;
    for (i = 0; i < rows; i++)          /* kept transposed: column j of the rows contiguous */
        for (j = 0; j < na; j++)
            l->E[level][(size_t)j * rows + i] = c->E[(size_t)i * na + j];
    l->valid[level] = 1;
    l->ep[level].state = 0;
    return 0;
}

/* level j of ladder l as the square of level j + 1: the rows of [[F], [0, I]]^2 = F[:, :rows] F plus
 * F's columns of the constant slots; 0, or -1 when out of memory */
static int square_up(GearContact *c, Ladder *l, int j)
{
    const int na = c->na, rows = PROP(c);
    const double *F = l->E[j + 1];
    double *S;
    int col, i;
    if (!l->E[j] && !(l->E[j] = (double *)malloc(sizeof(double) * (size_t)rows * na)))
        return -1;
    S = l->E[j];
    for (col = 0; col < na; col++) {
        double *s = S + (size_t)col * rows;
        memset(s, 0, sizeof(double) * (size_t)rows);
        gear_axpy_matvec(c->simd, rows, rows, F, F + (size_t)col * rows, s);
        if (col >= rows)
            for (i = 0; i < rows; i++)
                s[i] += F[(size_t)col * rows + i];
    }
    l->valid[j] = 1;
    l->ep[j].state = 0;
    return 0;
}

/* exp(A length) for rho length <= GEAR_BRACKET_REACH into c->E (na x na row-major; the rows of the held
 * slots the identity) by the Taylor series of the generator: S = I + (A length) S / m from the last term
 * down, A length applied in its compressed rows (ContactStepper._exponential); uses c->B */
static void taylor_matrix(GearContact *c, const ModeData *md, double length)
{
    const int na = c->na;
    double *S = c->E, *N = c->B;
    int m, i, j, k;
    for (i = 0; i < na; i++)
        for (j = 0; j < na; j++)
            S[(size_t)i * na + j] = i == j ? 1.0 : 0.0;
    for (m = taylor_terms(c->rho * length); m >= 1; m--) {
        for (i = 0; i < na; i++) {   /* N = (A length) S, row i over the row's entries in order */
            double *n = N + (size_t)i * na;
            memset(n, 0, sizeof(double) * (size_t)na);
            for (k = md->start[i]; k < md->start[i + 1]; k++) {
                const double a = md->val[k] * length, *s = S + (size_t)md->col[k] * na;
                for (j = 0; j < na; j++)
                    n[j] += a * s[j];
            }
        }
        for (i = 0; i < na; i++)
            for (j = 0; j < na; j++)
                S[(size_t)i * na + j] = N[(size_t)i * na + j] / m + (i == j ? 1.0 : 0.0);
    }
}

/* level `level` of ladder l by the Taylor series of the generator (taylor_matrix), for rho length <=
 * GEAR_BRACKET_REACH; 0, or -1 when out of memory */
static int fill_taylor(GearContact *c, Ladder *l, const ModeData *md, double key, int level)
{
    const int na = c->na, rows = PROP(c);
    int i, j;
    if (!l->E[level] && !(l->E[level] = (double *)malloc(sizeof(double) * (size_t)rows * na)))
        return -1;
    taylor_matrix(c, md, ldexp(key, -level));
    for (i = 0; i < rows; i++)          /* kept transposed: column j of the rows contiguous */
        for (j = 0; j < na; j++)
            l->E[level][(size_t)j * rows + i] = c->E[(size_t)i * na + j];
    l->valid[level] = 1;
    l->ep[level].state = 0;
    return 0;
}

/* rows of y -> y(t + key/2^level) for e, theta_r, omega_r, off, off' and off'' in `mode`
 * (ContactStepper._ladder): per (mode, key) the levels in use; at the bracket level and deeper (rho length
 * <= 1) the Taylor series, a level above it squared up from the next computed one below it, down to the
 * bracket level `bottom`; with no events possible a level too long for the series its matrix exponential;
 * NULL when out of memory */
static const double *ladder_rows(GearContact *c, const Mode *mode, double key, int level, int bottom)
{
    Ladder *l = ladder(c, mode_code(mode), key);
    if (!l->valid[level]) {
        const ModeData *md = mode_data(c, mode);
        if (!md)
            return NULL;
        if (c->rho * ldexp(key, -level) <= GEAR_BRACKET_REACH) {
            if (fill_taylor(c, l, md, key, level) != 0)
                return NULL;
        } else if (level >= bottom) {
            if (fill_expm(c, l, mode, key, level) != 0)
                return NULL;
        } else {
            int k = bottom, j;
            for (j = level + 1; j <= bottom; j++)
                if (l->valid[j]) {
                    k = j;
                    break;
                }
            if (!l->valid[k] && fill_taylor(c, l, md, key, k) != 0)
                return NULL;
            for (j = k - 1; j >= level; j--)
                if (square_up(c, l, j) != 0)
                    return NULL;
        }
    }
    return l->E[level];
}

/* X = int_0^length e^{A't} H e^{At} dt = length sum_m T_m / (m + 1), T_0 = H, T_m = length/m (A' T_{m-1} +
 * (A' T_{m-1})') (ContactStepper._heat_series; the terms shrink as (2 rho length)^m / m!) */
static void heat_series(GearContact *c, const ModeData *md, double length, double *X)
{
    const int na = c->na;
    const size_t nn = (size_t)na * na;
    double *T = c->T1, *N = c->T2;
    size_t q;
    int m, i, j, k, terms = taylor_terms(2.0 * c->rho * length) + 1;
    memcpy(T, md->H, sizeof(double) * nn);
    memcpy(X, md->H, sizeof(double) * nn);
    for (m = 1; m <= terms; m++) {
        memset(N, 0, sizeof(double) * nn);   /* N = A' T: row k of A's entries (k, i) add a T[k, :] to row i */
        for (k = 0; k < na; k++)
            for (q = (size_t)md->start[k]; q < (size_t)md->start[k + 1]; q++) {
                const double a = md->val[q], *t = T + (size_t)k * na;
                double *n = N + (size_t)md->col[q] * na;
                for (j = 0; j < na; j++)
                    n[j] += a * t[j];
            }
        for (i = 0; i < na; i++)
            for (j = 0; j < na; j++)
                T[(size_t)i * na + j] = (N[(size_t)i * na + j] + N[(size_t)j * na + i]) * (length / m);
        for (q = 0; q < nn; q++)
            X[q] += T[q] / (m + 1);
    }
    for (q = 0; q < nn; q++)
        X[q] *= length;
}

/* out = A B and out = A' B for n x n row-major matrices, row by row with gear_axpy_matvec (each entry
 * summed over k in ascending order); x: n doubles of scratch (mul_tn) */
static void mul_nn(GearSimd simd, int n, const double *A, const double *B, double *out)
{
    int i, j;
    for (i = 0; i < n; i++) {
        double *o = out + (size_t)i * n;
        for (j = 0; j < n; j++)
            o[j] = 0.0;
        gear_axpy_matvec(simd, n, n, B, A + (size_t)i * n, o);
    }
}

static void mul_tn(GearSimd simd, int n, const double *A, const double *B, double *out, double *x)
{
    int i, j, k;
    for (i = 0; i < n; i++) {
        double *o = out + (size_t)i * n;
        for (k = 0; k < n; k++)
            x[k] = A[(size_t)k * n + i];
        for (j = 0; j < n; j++)
            o[j] = 0.0;
        gear_axpy_matvec(simd, n, n, B, x, o);
    }
}

/* X of level j as X(2L) = X(L) + P' X(L) P from level j + 1, P the full propagator of level j + 1 (its
 * rows completed by the identity rows of the held slots); uses c->A, c->T1, c->T2 and c->z */
static int double_up(GearContact *c, Ladder *l, int j)
{
    const int na = c->na, rows = PROP(c);
    const size_t nn = (size_t)na * na;
    const double *X = l->X[j + 1], *E = l->E[j + 1];
    double *P = c->A, *PX = c->T1, *Y = c->T2, *out;
    size_t q;
    int k, m;
    if (!l->X[j] && !(l->X[j] = (double *)malloc(sizeof(double) * nn)))
        return -1;
    out = l->X[j];
    for (k = 0; k < na; k++)   /* P[k][m]: row k < rows from E (kept transposed), else the identity */
        for (m = 0; m < na; m++)
            P[(size_t)k * na + m] = k < rows ? E[(size_t)m * rows + k] : (k == m ? 1.0 : 0.0);
    mul_tn(c->simd, na, P, X, PX, c->z);
    mul_nn(c->simd, na, PX, P, Y);
    for (q = 0; q < nn; q++)
        out[q] = X[q] + Y[q];
    l->xvalid[j] = 1;
    l->xp[j].state = 0;
    return 0;
}

/* X := X' (n x n, row-major) */
static void transpose(int n, double *X)
{
    int i, j;
    for (i = 0; i < n; i++)
        for (j = i + 1; j < n; j++) {
            const double t = X[(size_t)i * n + j];
            X[(size_t)i * n + j] = X[(size_t)j * n + i];
            X[(size_t)j * n + i] = t;
        }
}

/* X of a level too long for the series where no events are possible: from the level k of the series,
 * doubled up k - level times with the series' propagator P squared up, X = X + P' X P, P = P P (Van Loan's
 * block exponential would hold e^{z length} of the fastest kernel rate, e^135 at 10 us) */
static void heat_doubled(GearContact *c, const ModeData *md, double key, int level, double *X)
{
    const int na = c->na;
    const size_t nn = (size_t)na * na;
    const int k = levels(key, c->rho / GEAR_BRACKET_REACH);
    double *P = c->E, *PX = c->T1, *Y = c->T2, *tmp = c->A;
    size_t q;
    int j;
    heat_series(c, md, ldexp(key, -k), X);
    taylor_matrix(c, md, ldexp(key, -k));   /* P in c->E */
    for (j = 0; j < k - level; j++) {
        mul_tn(c->simd, na, P, X, PX, c->z);
        mul_nn(c->simd, na, PX, P, Y);
        for (q = 0; q < nn; q++)
            X[q] = X[q] + Y[q];
        mul_nn(c->simd, na, P, P, tmp);
        memcpy(P, tmp, sizeof(double) * nn);
    }
}

/* X with y0' X y0 = int heat flow over a piece of key/2^level from y0 in `mode` (ContactStepper._integral):
 * kept per (mode, key) and level beside the ladder; at the bracket level and deeper the Taylor series of
 * int e^{A't} H e^{At} dt, above it X(2L) = X(L) + E(L)' X(L) E(L) from the level below (whose propagators
 * the ladder has); with no events possible a level too long for the series from the level of the series
 * (heat_doubled); NULL when out of memory. The mode dissipates (md->H). */
static const double *integral(GearContact *c, const Mode *mode, const ModeData *md, double key, int level,
                              int bottom)
{
    const int na = c->na;
    Ladder *l = ladder(c, mode_code(mode), key);
    const double length = ldexp(key, -level);
    int k, j;
    if (l->xvalid[level])
        return l->X[level];
    if (c->rho * length <= GEAR_BRACKET_REACH || level >= bottom) {
        if (!l->X[level] && !(l->X[level] = (double *)malloc(sizeof(double) * (size_t)na * na)))
            return NULL;
        if (c->rho * length <= GEAR_BRACKET_REACH)
            heat_series(c, md, length, l->X[level]);
        else
            heat_doubled(c, md, key, level, l->X[level]);
        transpose(na, l->X[level]);
        l->xvalid[level] = 1;
        l->xp[level].state = 0;
        return l->X[level];
    }
    k = bottom;
    for (j = level + 1; j <= bottom; j++)
        if (l->xvalid[j]) {
            k = j;
            break;
        }
    if (!l->xvalid[k]) {
        if (!l->X[k] && !(l->X[k] = (double *)malloc(sizeof(double) * (size_t)na * na)))
            return NULL;
        heat_series(c, md, ldexp(key, -k), l->X[k]);
        transpose(na, l->X[k]);
        l->xvalid[k] = 1;
        l->xp[k].state = 0;
    }
    for (j = k - 1; j >= level; j--) {   /* X(2L)' = X(L)' + P' X(L)' P: the doubling of the transposed */
        if (!ladder_rows(c, mode, key, j + 1, bottom))
            return NULL;
        if (double_up(c, l, j) != 0)
            return NULL;
    }
    return l->X[level];
}

/* y' X y from XT = X', as (X y) (gear_axpy_matvec: each entry summed over the columns in order) then the
 * dot product with y; uses c->z2 */
static double quadratic(const GearContact *c, const double *XT, const Packed *p, const double *y)
{
    const int na = c->na;
    double *u = c->z2;
    int i;
    for (i = 0; i < na; i++)
        u[i] = 0.0;
    if (p)
        sparse_matvec(p, na, y, u);
    else
        gear_axpy_matvec(c->simd, na, na, XT, y, u);
    return gear_dot(na, y, u);
}

/* ---- events ---------------------------------------------------------------------------------- */
/* the state of a frictional shaft after `state` at speed omega with its break-away values (Losses.classify):
 * a moving shaft keeps its direction while it moves that way, else (and when stuck) the at-rest rule */
static int classify(int state, double omega, double plus, double minus)
{
    if ((state == 1 || state == -1) && state * omega > 0.0)
        return state;
    return plus > 0.0 ? 1 : (minus > 0.0 ? -1 : STUCK);
}

/* the mode of event quantities q (the rows of the current mode's Q y) after `mode` (ContactStepper._mode_from):
 * per mesh (side, transmits, stiffness level), then the shaft states */
static void mode_from(const GearContact *c, const double *q, const Mode *mode, Mode *out)
{
    Mode next;
    int i, j;
    for (i = 0; i < 2; i++) {
        const GearExcitation *m = &c->ex[i];
        int side, transmits;
        if (c->two_sided[i]) {   /* with an efficiency on it the sign of its force, changed past -side floor */
            side = mode->v[i][0];
            if (c->signed_mesh[i] && side * q[2 + 2 * i] + c->sign_floor[i] < 0.0)
                side = -side;
            transmits = 1;
        } else if (q[i] > c->half_gap[i]) {   /* F_el pushes (1), pulls (0) or is bounded (2) (events.flank_state) */
            side = 1;
            transmits = q[2 + 2 * i] >= 0.0;
            if (transmits && c->bound[i] && q[8 + 2 * i] > 0.0)
                transmits = 2;
        } else if (q[i] < -c->half_gap[i]) {
            side = -1;
            transmits = q[3 + 2 * i] <= 0.0;
            if (transmits && c->bound[i] && q[9 + 2 * i] < 0.0)
                transmits = 2;
        } else {
            side = 0;
            transmits = 0;
        }
        next.v[i][0] = side;
        next.v[i][1] = transmits;
        next.v[i][2] = m->dbl > 0.0 ? gear_level(m, gear_position(m, q[6 + i])) : 0;
    }
    memcpy(next.shaft, mode->shaft, sizeof next.shaft);
    for (j = 0; j < c->nfrictional; j++) {
        const int row = c->shaft_rows + 3 * j, k = c->frictional[j];
        next.shaft[k] = classify(next.shaft[k], q[row], q[row + 1], q[row + 2]);
    }
    *out = next;
}

static int same_mode(const Mode *a, const Mode *b)
{
    return memcmp(a, b, sizeof *a) == 0;
}

/* the roll positions [lo, hi) between which the stiffness level stays `level` around x */
static void zone(const GearExcitation *m, double x, int level, double *lo, double *hi)
{
    const double n = floor(x);
    *lo = level ? n : n + m->dbl;
    *hi = level ? n + m->dbl : n + 1.0;
}

/* the distances of mesh i's roll position to the lower (v[0]) and the upper (v[1]) edge of its stiffness
 * zone, as (at the start, at the end, rate dt at the start, at the end) of a piece of dt (ra, rb: R y at
 * both ends); positive inside (ContactStepper._zone_edges) */
static void zone_edges(const GearContact *c, int i, const double *ra, const double *rb, double dt, double v[2][4])
{
    const GearExcitation *m = &c->ex[i];
    const double gg = m->teeth / GEAR_TWO_PI;
    const double xa = gear_position(m, ra[6 + i]), xb = gear_position(m, rb[6 + i]);
    const double ea = dt * gg * ra[c->nq + 6 + i], eb = dt * gg * rb[c->nq + 6 + i];
    double lo, hi;
    zone(m, xa, c->mode.v[i][2], &lo, &hi);
    v[0][0] = xa - lo, v[0][1] = xb - lo, v[0][2] = ea, v[0][3] = eb;
    v[1][0] = hi - xa, v[1][1] = hi - xb, v[1][2] = -ea, v[1][3] = -eb;
}

/* sigma in (0, 1) where the cubic Hermite interpolant of the values u0, u1 >= 0 and the slopes e0, e1
 * at 0, 1 comes below `margin`, or -1 (events.dip) */
static double dip(double u0, double u1, double e0, double e1, double margin)
{
    const double d = u1 - u0;
    double c2, c3, a, b, roots[2], best = margin, where = -1.0;
    int n = 0, k;
    if (e0 >= 0.0 && e1 <= 0.0)
        return -1.0;
    if ((u0 < u1 ? u0 : u1) > 0.25 * (fabs(e0 - d) > fabs(e1 - d) ? fabs(e0 - d) : fabs(e1 - d)) + margin)
        return -1.0;
    c2 = 3.0 * d - 2.0 * e0 - e1;
    c3 = e0 + e1 - 2.0 * d;
    a = 3.0 * c3;
    b = 2.0 * c2;
    if (a == 0.0) {
        if (b != 0.0)
            roots[n++] = -e0 / b;
    } else {
        const double disc = b * b - 4.0 * a * e0;
        double q;
        if (disc < 0.0)
            return -1.0;
        q = -0.5 * (b + copysign(sqrt(disc), b));
        if (q != 0.0) {
            roots[n++] = q / a;
            roots[n++] = e0 / q;
        } else {
            roots[n++] = 0.0;
        }
    }
    for (k = 0; k < n; k++) {
        const double s = roots[k];
        if (0.0 < s && s < 1.0) {
            const double v = u0 + s * (e0 + s * (c2 + s * c3));
            if (v < best) {
                best = v;
                where = s;
            }
        }
    }
    return where;
}

/* sigma in [0, 1] where the cubic Hermite interpolant of the values u0 >= 0 >= u1 and the slopes e0, e1
 * crosses zero: four Newton steps from the chord, kept inside [0, 1] (events.cubic_root) */
static double cubic_root(double u0, double u1, double e0, double e1)
{
    const double chord = u0 > u1 ? u0 / (u0 - u1) : 1.0, d = u1 - u0;
    const double c2 = 3.0 * d - 2.0 * e0 - e1, c3 = e0 + e1 - 2.0 * d;
    double s = chord;
    int k;
    for (k = 0; k < 4; k++) {
        const double slope = e0 + s * (2.0 * c2 + 3.0 * s * c3);
        if (slope == 0.0)
            return chord;
        s -= (u0 + s * (e0 + s * (c2 + s * c3))) / slope;
        if (!(0.0 <= s && s <= 1.0))
            return chord;
    }
    return s;
}

/* whether an event quantity, in the mode at both ends of a piece of dt (ra, rb: R y there), may leave
 * it inside (ContactStepper._suspect) */
static int suspect(const GearContact *c, const ModeData *md, const double *ra, const double *rb, double dt)
{
    const double wl = md->omega * dt, scale = wl * wl / 32.0;
    int k, i;
    for (k = 0; k < md->nq; k++) {
        const Quantity *q = &md->q[k];
        const double u0 = fmax(q->s * (ra[q->row] - q->c), 0.0), u1 = q->s * (rb[q->row] - q->c);
        const double e0 = q->s * dt * ra[c->nq + q->row], e1 = q->s * dt * rb[c->nq + q->row];
        if (dip(u0, u1, e0, e1, scale * (fabs(u1 - u0) + fabs(e0) + fabs(e1))) >= 0.0)
            return 1;
    }
    for (i = 0; i < 2; i++) {
        if (c->ex[i].dbl > 0.0) {
            double v[2][4];
            int s;
            zone_edges(c, i, ra, rb, dt, v);
            for (s = 0; s < 2; s++) {
                const double u0 = fmax(v[s][0], 0.0), u1 = fmax(v[s][1], 0.0);
                if (dip(u0, u1, v[s][2], v[s][3], scale * (fabs(u1 - u0) + fabs(v[s][2]) + fabs(v[s][3]))) >= 0.0)
                    return 1;
            }
        }
    }
    return 0;
}

/* the smallest of n > 0 values */
static double first_of(const double *x, int n)
{
    double m = x[0];
    int k;
    for (k = 1; k < n; k++)
        if (x[k] < m)
            m = x[k];
    return m;
}

/* K[m] = ((A length)^m y) / m!, m = 0 .. terms: y(t + tau length) = sum_m K[m] tau^m, and the event
 * quantities' coefficients Cq = Q K' of the mode of md (ContactStepper._series); the number of terms */
static int series(GearContact *c, const ModeData *md, double length)
{
    const int na = c->na, terms = taylor_terms(c->rho * length);
    int m, i;
    memcpy(c->K, c->y, sizeof(double) * (size_t)na);
    for (m = 1; m <= terms; m++)   /* (A length)^m y, then over m! */
        apply_generator(c, md, length, c->K + (size_t)(m - 1) * na, c->K + (size_t)m * na);
    for (m = 0; m <= terms; m++)
        for (i = 0; i < na; i++)
            c->K[(size_t)m * na + i] *= INVERSE_FACTORIALS[m];
    for (m = 0; m <= terms; m++) {   /* Cq = Q K' */
        double q[NQ_MAX];
        event_values(c, md, c->K + (size_t)m * na, q);
        for (i = 0; i < c->nq; i++)
            c->Cq[(size_t)i * N_TERMS + m] = q[i];
    }
    return terms;
}

/* the nq event quantities at tau on the series (terms + 1 coefficients each) */
static void values_at(const GearContact *c, int terms, double tau, double q[NQ_MAX])
{
    double pw[N_TERMS];
    int i, m;
    pw[0] = 1.0;
    for (m = 1; m <= terms; m++)
        pw[m] = pw[m - 1] * tau;
    for (i = 0; i < c->nq; i++)
        q[i] = gear_dot(terms + 1, c->Cq + (size_t)i * N_TERMS, pw);
}

/* one event quantity on the series: a row of Q (kind 0) or the roll position of mesh `mesh` (kind 1) */
typedef struct {
    const GearContact *c;
    int terms;
    double length;
    int kind;
    Quantity q;             /* kind 0 */
    int mesh, level;        /* kind 1 */
    double lo, hi;
} Probe;

/* whether the mode holds at tau for the quantity, and its distance to the edge there (*u) */
static int probe_at(const Probe *p, double tau, double *u)
{
    double q[NQ_MAX];
    values_at(p->c, p->terms, tau, q);
    if (p->kind == 0) {
        *u = p->q.s * (q[p->q.row] - p->q.c);
        return p->q.strict ? *u > 0.0 : *u >= 0.0;
    } else {
        const GearExcitation *m = &p->c->ex[p->mesh];
        const double x = gear_position(m, q[6 + p->mesh]);
        *u = fmin(x - p->lo, p->hi - x);
        return gear_level(m, x) == p->level;
    }
}

/* the root of one quantity's distance to the edge of the mode on [a, b] (in the mode at a, not at b):
 * Illinois down to a bracket of event_tolerance/length, then the chord's root in it; *end: the bracket's
 * end, where the mode was found to have changed (events.locate) */
static double locate(const Probe *p, double a, double b, double ga, double gb, double *end)
{
    const double tol = p->c->event_tolerance / p->length;
    double width = b - a, fa, fb;
    int last = 0, slow = 0, it;
    ga = fmax(ga, 0.0);
    gb = fmin(gb, 0.0);
    fa = ga;
    fb = gb;
    for (it = 0; it < 200; it++) {
        const double mid = 0.5 * (a + b);
        double x = mid, gx;
        int inside;
        if (b - a <= tol || !(a < mid && mid < b))
            break;
        if (slow < 2 && ga > 0.0 && gb < 0.0) {
            x = a + (b - a) * (ga / (ga - gb));
            if (!(a < x && x < b))
                x = mid;
        }
        inside = probe_at(p, x, &gx);
        if (inside) {
            a = x;
            fa = ga = fmax(gx, 0.0);
            if (last > 0)
                gb *= 0.5;
            last = 1;
        } else {
            b = x;
            fb = gb = fmin(gx, 0.0);
            if (last < 0)
                ga *= 0.5;
            last = -1;
        }
        if (b - a <= 0.5 * width) {
            width = b - a;
            slow = 0;
        } else {
            slow++;
        }
    }
    *end = b;
    if (fa > 0.0 && fb < 0.0)
        return a + (b - a) * (fa / (fa - fb));
    return fa == 0.0 ? a : b;
}

/* the first exit of one quantity before `limit` (-1: none; *end as locate gives it) from its distances u,
 * flags ok and rates e at the samples (events.scan) */
static double scan(const Probe *p, const double *u, const int *ok, const double *e, double limit, double *end)
{
    int j;
    for (j = 1; j <= GEAR_SAMPLES; j++) {
        const double a = (double)(j - 1) / GEAR_SAMPLES, b = (double)j / GEAR_SAMPLES;
        const double ua = fmax(u[j - 1], 0.0);
        double sigma;
        if (a >= limit)
            break;
        if (!ok[j])
            return locate(p, a, b, ua, u[j], end);
        sigma = dip(ua, u[j], e[j - 1], e[j], 0.0);
        if (sigma >= 0.0) {
            const double tc = a + sigma / GEAR_SAMPLES;
            double uc;
            if (!probe_at(p, tc, &uc))
                return locate(p, a, tc, ua, uc, end);
        }
    }
    return -1.0;
}

/* the root tau in (0, 1] of the first event on the series of `terms` terms over `length` (-1: none) and
 * *end, the end of its root finder's bracket, where its new mode is classified (ContactStepper._first_exit) */
static double first_exit(const GearContact *c, const ModeData *md, int terms, double length, double *end)
{
    double samples[GEAR_SAMPLES + 1][NQ_MAX], rates[GEAR_SAMPLES + 1][NQ_MAX];
    double exits[N_QUANTITIES + 2], ends[N_QUANTITIES + 2], exit_end = 0.0;
    double u[GEAR_SAMPLES + 1], e[GEAR_SAMPLES + 1];
    int ok[GEAR_SAMPLES + 1], n = 0, j, k, i, t;
    Probe p;
    p.c = c;
    p.terms = terms;
    p.length = length;
    for (j = 0; j <= GEAR_SAMPLES; j++) {
        const double tau = (double)j / GEAR_SAMPLES;
        values_at(c, terms, tau, samples[j]);
        for (i = 0; i < c->nq; i++) {   /* d q / d tau = sum_m m tau^(m-1) coefficient m */
            double s = 0.0, pw = 1.0;
            for (t = 1; t <= terms; t++) {
                s += t * pw * c->Cq[(size_t)i * N_TERMS + t];
                pw *= tau;
            }
            rates[j][i] = s;
        }
    }
#define LIMIT() (n ? first_of(exits, n) : 2.0)
    for (k = 0; k < md->nq; k++) {
        const Quantity *q = &md->q[k];
        double exit_at;
        p.kind = 0;
        p.q = *q;
        for (j = 0; j <= GEAR_SAMPLES; j++) {
            u[j] = q->s * (samples[j][q->row] - q->c);
            ok[j] = q->strict ? u[j] > 0.0 : u[j] >= 0.0;
            e[j] = q->s * rates[j][q->row] / GEAR_SAMPLES;
        }
        exit_at = scan(&p, u, ok, e, LIMIT(), &exit_end);
        if (exit_at >= 0.0) {
            ends[n] = exit_end;
            exits[n++] = exit_at;
        }
    }
    for (i = 0; i < 2; i++) {
        const GearExcitation *m = &c->ex[i];
        const double gg = m->teeth / GEAR_TWO_PI;
        double exit_at;
        if (!(m->dbl > 0.0))
            continue;
        p.kind = 1;
        p.mesh = i;
        p.level = c->mode.v[i][2];
        zone(m, gear_position(m, samples[0][6 + i]), p.level, &p.lo, &p.hi);
        for (j = 0; j <= GEAR_SAMPLES; j++) {
            const double x = gear_position(m, samples[j][6 + i]);
            const double dist = fmin(x - p.lo, p.hi - x);
            const double rate = gg * rates[j][6 + i] / GEAR_SAMPLES;
            ok[j] = gear_level(m, x) == p.level;
            u[j] = ok[j] ? fmax(dist, 0.0) : dist;
            e[j] = x - p.lo < p.hi - x ? rate : -rate;
        }
        exit_at = scan(&p, u, ok, e, LIMIT(), &exit_end);
        if (exit_at >= 0.0) {
            ends[n] = exit_end;
            exits[n++] = exit_at;
        }
    }
#undef LIMIT
    if (!n)
        return -1.0;
    {   /* the earliest root (the first of equal ones), with its bracket's end */
        int first = 0;
        for (k = 1; k < n; k++)
            if (exits[k] < exits[first])
                first = k;
        *end = ends[first];
        return exits[first];
    }
}

/* int heat flow over the first `root` (of 1) of the series K over `rest` (s): sum_mn (K H K')_mn rest
 * root^(m+n+1)/(m+n+1) (ContactStepper._series_heat), on the nonzero rows and entries of H only: H is
 * sparse (the kernel states' diagonal, the rows of g' and of the speeds, the force rows where a limit
 * acts), the dense H K would be na^2 per term, 20 times the rest of a bracket piece's work. Column n of
 * K H K' over the nonzero rows r: p[m] = sum_r K[m][hrow[r]] (H K[n])[hrow[r]] (gear_axpy_matvec) */
static double series_heat(GearContact *c, const ModeData *md, int terms, double rest, double root)
{
    const int na = c->na, nt = terms + 1, nr = md->nh;
    double *KT = c->KH, *HK = c->KH + (size_t)N_TERMS * na, w[2 * N_TERMS], p[N_TERMS], sum = 0.0;
    int m, n, r, q;
    for (r = 0; r < nr; r++)   /* KT[r][m] = K[m][hrow[r]] */
        for (m = 0; m < nt; m++)
            KT[(size_t)r * nt + m] = c->K[(size_t)m * na + md->hrow[r]];
    for (n = 0; n < nt; n++) {   /* HK[n][r] = (H K[n])[hrow[r]], over the row's entries in column order */
        const double *k = c->K + (size_t)n * na;
        for (r = 0; r < nr; r++) {
            double v = 0.0;
            for (q = md->hstart[r]; q < md->hstart[r + 1]; q++)
                v += md->hval[q] * k[md->hcol[q]];
            HK[(size_t)n * nr + r] = v;
        }
    }
    for (m = 1; m <= 2 * terms + 1; m++)
        w[m] = pow(root, (double)m) / m;
    for (n = 0; n < nt; n++) {
        for (m = 0; m < nt; m++)
            p[m] = 0.0;
        gear_axpy_matvec(c->simd, nt, nr, KT, HK + (size_t)n * nr, p);
        for (m = 0; m < nt; m++)
            sum += p[m] * w[m + n + 1];
    }
    sum *= rest;
    return md->passive && sum < 0.0 ? 0.0 : sum;   /* as in a piece */
}

static double form(const GearContact *c, const double *X, const double *y);

/* take `mode` at the state now (ContactStepper._enter): with the balance, the change of energy_stored that
 * the change of mode makes at a fixed state is kept apart (the form depends on each mesh's side and
 * stiffness level only); 0, or -1 when out of memory */
static int enter(GearContact *c, const Mode *mode)
{
    if (c->balance && (mode->v[0][0] != c->mode.v[0][0] || mode->v[0][2] != c->mode.v[0][2]
                       || mode->v[1][0] != c->mode.v[1][0] || mode->v[1][2] != c->mode.v[1][2])) {
        const ModeData *to = mode_data(c, mode), *from = mode_data(c, &c->mode);
        if (!to || !from)
            return -1;
        c->jumps += form(c, to->S, c->y) - form(c, from->S, c->y);
    }
    c->mode = *mode;
    return 0;
}

/* a bracket piece of `length` from the current state: each event located on the Taylor series of its
 * mode, the state taken at the event, the rest of the piece in the new mode (ContactStepper._bracket);
 * 0, or -1 when out of memory */
static int bracket(GearContact *c, double length)
{
    const int na = c->na;
    double done = 0.0;
    int count;
    for (count = 0; count <= GEAR_MAX_BRACKET_EVENTS; count++) {
        const double rest = length - done;
        const ModeData *md;
        double tau, end = 1.0, root, q[NQ_MAX], pw[N_TERMS];
        int terms, m, i;
        Mode mode;
        if (!(rest > 0.0))   /* the last event at the end of the piece */
            return 0;
        if (!(md = mode_data(c, &c->mode)))
            return -1;
        terms = series(c, md, rest);
        tau = count < GEAR_MAX_BRACKET_EVENTS ? first_exit(c, md, terms, rest, &end) : -1.0;
        root = tau < 0.0 ? 1.0 : tau;
        if (md->H && !c->balance)
            c->dissipated += series_heat(c, md, terms, rest, root);
        pw[0] = 1.0;
        for (m = 1; m <= terms; m++)
            pw[m] = tau < 0.0 ? 1.0 : pw[m - 1] * tau;
        for (i = 0; i < na; i++) {   /* y = sum_m pw[m] K[m], summed over m in ascending order */
            double v = 0.0;
            for (m = 0; m <= terms; m++)
                v += pw[m] * c->K[(size_t)m * na + i];
            c->y[i] = v;
        }
        if (tau < 0.0) {
            event_values(c, md, c->y, q);
        } else {   /* the new mode as at the end of the root finder's bracket */
            values_at(c, terms, end, q);
        }
        mode_from(c, q, &c->mode, &mode);
        if (enter(c, &mode) != 0)
            return -1;
        c->ra_valid = 0;
        if (tau < 0.0)
            return 0;
        done += root * rest;
    }
    return 0;
}

/* internal steps 2^level per step: a roll advance of half a stiffness zone or 1/steps_per_mesh_cycle
 * of a cycle at most (ContactStepper._start_level) */
static int start_level(const GearContact *c, double h)
{
    const double *y = c->y;
    int level = 0, i;
    for (i = 0; i < 2; i++) {
        const GearExcitation *m = &c->ex[i];
        const int sh = m->shaft;
        double limit, speed, advance;
        if (!(m->dbl > 0.0 || gear_has_ste(m)))
            continue;
        limit = 0.5 * gear_zone(m);
        if (1.0 / c->steps_per_mesh_cycle < limit)
            limit = 1.0 / c->steps_per_mesh_cycle;
        speed = fabs(c->u0[sh] * y[OMR(c)] + driver(c, sh, y[2], y[3])) + fabs(c->u0[sh] * y[FA(c)]) * h;
        advance = m->teeth * speed * h / GEAR_TWO_PI;
        if (advance > limit) {
            const double need = ceil(log2(advance / limit));
            if (!(need <= GEAR_MAX_LEVEL))
                return GEAR_MAX_LEVEL;
            if (need > level)
                level = (int)need;
        }
    }
    return level;
}

/* off a cubic in time over the piece dt (E: the piece's propagator rows): its value (continuous) and the
 * rate of e now, the value and rate of e at the roll position where the piece ends, that end the piece's
 * own propagation twice: with the transmission error as last aimed, then as aimed
 * (ContactStepper._aim_error) */
static void aim_error(GearContact *c, double dt, const double *E)
{
    double *y = c->y;
    const int na = c->na, rows = PROP(c);
    const int aim[6] = {0, 1, 2, 3, THR(c), OMR(c)};
    int pass, i, j;
    for (pass = 0; pass < 2; pass++) {
        double ahead[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};   /* delta, v, theta_r, omega_r at the end */
        for (j = 0; j < na; j++)
            for (i = 0; i < 6; i++)
                ahead[i] += E[(size_t)j * rows + aim[i]] * y[j];
        for (i = 0; i < 2; i++) {
            const GearExcitation *m = &c->ex[i];
            const int sh = m->shaft;
            const double u = c->u0[sh];
            double theta, omega, end, rate, gap, turn, jerk;
            if (!gear_has_ste(m))
                continue;
            theta = u * y[THR(c)] + driver(c, sh, y[0], y[1]);
            omega = u * y[OMR(c)] + driver(c, sh, y[2], y[3]);
            end = gear_position(m, u * ahead[4] + driver(c, sh, ahead[0], ahead[1]));
            rate = gear_error_slope(m, gear_position(m, theta)) * m->teeth * omega / GEAR_TWO_PI;
            gap = gear_error(m, end) - y[OFF(c) + i] - rate * dt;   /* value left to off'' and off''' */
            turn = gear_error_slope(m, end) * m->teeth * (u * ahead[5] + driver(c, sh, ahead[2], ahead[3]))
                   / GEAR_TWO_PI - rate;                            /* rate left to off'' and off''' */
            jerk = (6.0 * turn * dt - 12.0 * gap) / (dt * dt * dt);
            y[RATE(c) + i] = rate;
            y[CURV(c) + i] = turn / dt - 0.5 * jerk * dt;
            y[JERK(c) + i] = jerk;
        }
    }
}

/* ---- stepping -------------------------------------------------------------------------------- */
/* the end of a piece of h/2^level in the current mode into ynew, from the ladder's rows E
 * (ContactStepper._propagate) */
static void propagate(GearContact *c, const ModeData *md, const double *E, const Packed *p, double key, int level,
                      double h)
{
    const int na = c->na, rows = PROP(c);
    const double *x = c->y;
    int i;
    if (h != key) {   /* E (y + (h - key)/2^level A y): first order in h - key */
        const double dh = ldexp(h - key, -level);
        apply_generator(c, md, 1.0, c->y, c->z);
        for (i = 0; i < na; i++)
            c->z[i] = c->y[i] + dh * c->z[i];
        x = c->z;
    }
    for (i = 0; i < rows; i++)
        c->ynew[i] = 0.0;
    if (p)
        sparse_matvec(p, na, x, c->ynew);
    else
        gear_axpy_matvec(c->simd, rows, na, E, x, c->ynew);
    memcpy(c->ynew + rows, c->y + rows, sizeof(double) * (size_t)(na - rows));
}

/* int heat flow over the piece of h/2^level from y to ynew (exact for h on the 9-digit grid, the rest to
 * first order; ContactStepper._heat); 0, or -1 when out of memory */
static int piece_heat(GearContact *c, const ModeData *md, double key, int level, int bottom, double h, double *heat)
{
    const double *X;
    const Packed *xp;
    *heat = 0.0;
    if (!md->H || c->balance)
        return 0;
    if (!(X = integral(c, &c->mode, md, key, level, bottom)))
        return -1;
    xp = packed(&ladder(c, mode_code(&c->mode), key)->xp[level], c->na, c->na, X);
    *heat = quadratic(c, X, xp, c->y);
    if (h != key)
        *heat += ldexp(h - key, -level) * quadratic(c, md->HT, NULL, c->ynew);
    if (md->passive && *heat < 0.0)   /* >= 0 exactly in a passive mode: a negative value is rounding */
        *heat = 0.0;
    return 0;
}

/* 0, or -1 when out of memory */
static int accept(GearContact *c, const Mode *mode, double heat)
{
    double *swap = c->y;
    c->y = c->ynew;
    c->ynew = swap;
    c->dissipated += heat;
    return enter(c, mode);
}

/* the whole step as one piece, the mode classified at its end (states near the float range;
 * ContactStepper._plain_piece); 0, or -1 when out of memory */
static int plain_piece(GearContact *c, double h, double key, int bottom)
{
    const ModeData *md = mode_data(c, &c->mode);
    const double *E;
    double q[NQ_MAX], heat;
    Mode mode;
    if (!md || !(E = ladder_rows(c, &c->mode, key, 0, bottom)))
        return -1;
    if (c->any_ste)
        aim_error(c, h, E);
    propagate(c, md, E, NULL, key, 0, h);
    event_values(c, md, c->ynew, q);
    mode_from(c, q, &c->mode, &mode);
    if (piece_heat(c, md, key, 0, bottom, h, &heat) != 0)
        return -1;
    if (accept(c, &mode, heat) != 0)
        return -1;
    c->ra_valid = 0;
    return 0;
}

/* sigma in [0, 1]: where, on their cubic Hermite interpolants, the first of the event quantities that have
 * left the mode by the end of the piece leaves it (ContactStepper._crossing) */
static double crossing(const GearContact *c, const ModeData *md, const double *ra, const double *rb, double dt)
{
    double best = 1.0;
    int k, i;
    for (k = 0; k < md->nq; k++) {
        const Quantity *q = &md->q[k];
        const double u1 = q->s * (rb[q->row] - q->c);
        if (u1 < 0.0 || (q->strict && u1 == 0.0))
            best = fmin(best, cubic_root(fmax(q->s * (ra[q->row] - q->c), 0.0), u1, q->s * dt * ra[c->nq + q->row],
                                         q->s * dt * rb[c->nq + q->row]));
    }
    for (i = 0; i < 2; i++) {
        if (c->ex[i].dbl > 0.0) {
            double v[2][4];
            zone_edges(c, i, ra, rb, dt, v);
            if (v[1][1] <= 0.0)   /* at or past the upper edge (the zone is [lo, hi)) */
                best = fmin(best, cubic_root(fmax(v[1][0], 0.0), v[1][1], v[1][2], v[1][3]));
            else if (v[0][1] < 0.0)
                best = fmin(best, cubic_root(fmax(v[0][0], 0.0), v[0][1], v[0][2], v[0][3]));
        }
    }
    return best;
}

static int piece(GearContact *c, double h, double key, int level, int bottom);

/* the piece h/2^level covered with the bracket piece of the estimated event (at sigma of the piece) at
 * the bracket level: the dyadic pieces before it (largest first), it, the dyadic pieces after it
 * (ContactStepper._jump); 0, or -1 when out of memory */
static int jump(GearContact *c, double h, double key, int level, int bottom, double sigma)
{
    const int k = bottom - level;
    const unsigned long long n = 1ULL << k;
    unsigned long long j = (unsigned long long)(sigma * (double)n), r;
    int i;
    if (j > n - 1)
        j = n - 1;
    for (i = k - 1; i >= 0; i--)
        if ((j >> i) & 1ULL)
            if (piece(c, h, key, level + k - i, bottom) != 0)
                return -1;
    if (piece(c, h, key, level + k, bottom) != 0)
        return -1;
    for (r = j + 1; r < n;) {
        const unsigned long long low = r & (~r + 1ULL);
        int bits = 0;
        while ((low >> bits) > 1ULL)
            bits++;
        if (piece(c, h, key, level + k - bits, bottom) != 0)
            return -1;
        r += low;
    }
    return 0;
}

/* advance by h/2^level: in halves where the mode's natural period asks for shorter pieces, or where an
 * event quantity leaves the mode at the end or may dip out of it inside (down to the bracket level
 * `bottom`, where the events are located) (ContactStepper._piece); 0, or -1 when out of memory */
static int piece(GearContact *c, double h, double key, int level, int bottom)
{
    const ModeData *md = mode_data(c, &c->mode);
    const double dt = ldexp(h, -level);
    const double *E;
    double ra[2 * NQ_MAX], rb[2 * NQ_MAX], heat;
    Mode mode;
    if (!md)
        return -1;
    if (dt * md->rate > 1.0 && level < GEAR_MAX_LEVEL) {
        if (piece(c, h, key, level + 1, bottom) != 0)
            return -1;
        return piece(c, h, key, level + 1, bottom);
    }
    if (!(E = ladder_rows(c, &c->mode, key, level, bottom)))
        return -1;
    if (c->any_ste) {
        aim_error(c, dt, E);
        c->ra_valid = 0;
    }
    if (!c->ra_valid) {
        event_rows(c, md, c->y, c->ra);
        c->ra_valid = 1;
    }
    memcpy(ra, c->ra, sizeof ra);
    propagate(c, md, E, packed(&ladder(c, mode_code(&c->mode), key)->ep[level], PROP(c), c->na, E), key, level,
              h);
    event_rows(c, md, c->ynew, rb);
    mode_from(c, rb, &c->mode, &mode);
    if (!isfinite(rb[0]) || (same_mode(&mode, &c->mode) && !suspect(c, md, ra, rb, dt))) {
        const int same = same_mode(&mode, &c->mode);
        if (piece_heat(c, md, key, level, bottom, h, &heat) != 0)
            return -1;
        if (accept(c, &mode, heat) != 0)
            return -1;
        c->ra_valid = same;
        memcpy(c->ra, rb, sizeof rb);
        return 0;
    }
    if (level < bottom) {
        if (!same_mode(&mode, &c->mode))
            return jump(c, h, key, level, bottom, crossing(c, md, ra, rb, dt));
        if (piece(c, h, key, level + 1, bottom) != 0)   /* a dip suspected: halves */
            return -1;
        return piece(c, h, key, level + 1, bottom);
    }
    return bracket(c, dt);
}

/* the ten outputs with the transmitted forces F (ContactStepper._write_outputs, Stepper._angles) */
static void outputs_of(const GearContact *c, const GearCore *g, const double F[2], double *out)
{
    const double *y = c->y;
    int k;
    out[0] = y[THR(c)] + driver(c, 0, y[0], y[1]);
    out[1] = (g->r[0] * out[0] - y[0]) / g->r[1];
    out[2] = (g->r[2] * out[1] - y[1]) / g->r[3];
    for (k = 0; k < 3; k++)
        out[3 + k] = c->u0[k] * y[OMR(c)] + driver(c, k, y[2], y[3]);
    out[6] = y[0];
    out[7] = y[1];
    out[8] = F[0];
    out[9] = F[1];
}

/* take the torques tau (rigid acceleration f) into the state; a stuck shaft may break away under them
 * (ContactStepper._new_torques); 0, or -1 when out of memory */
static int new_torques(GearContact *c, const double tau[3], double f, int huge_load)
{
    int i;
    c->y[FA(c)] = f;
    for (i = 0; i < 3; i++)
        c->y[TAU(c) + i] = tau[i];
    c->ra_valid = 0;
    c->tau_valid = 1;
    if ((c->mode.shaft[0] == STUCK || c->mode.shaft[1] == STUCK || c->mode.shaft[2] == STUCK) && !huge_load) {
        const ModeData *md = mode_data(c, &c->mode);
        double q[NQ_MAX];
        Mode mode;
        if (!md)
            return -1;
        event_values(c, md, c->y, q);
        mode_from(c, q, &c->mode, &mode);
        return enter(c, &mode);
    }
    return 0;
}

static int contact_step(GearStepper *s, const GearCore *g, double h, const double tau[3], double f,
                        double outputs[GEAR_N_OUTPUTS])
{
    GearContact *c = (GearContact *)s;
    const Mode mode = c->mode;
    const double dissipated = c->dissipated, jumps = c->jumps;
    const int huge_load = !(fabs(tau[0]) + fabs(tau[1]) + fabs(tau[2]) < GEAR_HUGE);
    double out[GEAR_N_OUTPUTS], F[2], key, *swap;
    int huge, level, pieces, bottom, i, rc = 0;
    unsigned long long k, n;
    memcpy(c->backup, c->y, sizeof(double) * (size_t)c->na);
    if (!c->tau_valid || c->y[TAU(c)] != tau[0] || c->y[TAU(c) + 1] != tau[1] || c->y[TAU(c) + 2] != tau[2])
        rc = new_torques(c, tau, f, huge_load);
    /* expected overflow near the float range (torques or a state left by them): one piece, no events */
    huge = huge_load || c->huge_state;
    level = huge ? 0 : start_level(c, h);
    if (h != c->step_h) {
        c->step_h = h;
        c->step_key = gear_step_key(h);
        c->step_cap = levels(h, c->worst_rate);
        c->step_bottom = c->events_possible ? levels(c->step_key, c->rho / GEAR_BRACKET_REACH) : 0;
        if (c->step_bottom > GEAR_MAX_LEVEL)
            c->step_bottom = GEAR_MAX_LEVEL;
    }
    key = c->step_key;
    bottom = c->step_bottom;
    pieces = !huge && c->step_cap > level ? c->step_cap : level;
    if (rc == 0 && ldexp(1.0, pieces) > GEAR_MAX_PIECES)
        rc = 2;
    if (rc == 0 && huge) {
        rc = plain_piece(c, h, key, bottom);
    } else if (rc == 0) {
        n = 1ULL << level;
        for (k = 0; k < n && rc == 0; k++)
            rc = piece(c, h, key, level, bottom);
    }
    if (rc == 0) {
        forces(c, &c->mode, c->y, F);
        outputs_of(c, g, F, out);
        for (i = 0; i < GEAR_N_OUTPUTS && rc == 0; i++)
            if (!isfinite(out[i]))
                rc = 1;
        for (i = 0; i < c->na && rc == 0; i++)
            if (!isfinite(c->y[i]))
                rc = 1;
    }
    if (rc != 0) {   /* the state as it was (the torques taken again at the next step) */
        swap = c->y;
        c->y = c->backup;
        c->backup = swap;
        c->mode = mode;
        c->dissipated = dissipated;
        c->jumps = jumps;
        c->ra_valid = 0;
        c->tau_valid = 0;
        return rc;
    }
    gear_work_step(&c->work, tau, out);
    c->huge_state = 0;
    for (i = 0; i < GEAR_N_OUTPUTS; i++)
        c->huge_state |= !(fabs(out[i]) < GEAR_HUGE);
    memcpy(outputs, out, sizeof out);
    return 0;
}

/* ---- the energy outputs (ContactStepper.energy) ---------------------------------------------- */
/* y' X y as (y' X) y */
static double form(const GearContact *c, const double *X, const double *y)
{
    const int na = c->na;
    double *u = c->z2, s = 0.0;
    int j;
    memset(u, 0, sizeof(double) * (size_t)na);
    gear_axpy_matvec(c->simd, na, na, X, y, u);   /* u = y' X: the rows of X added in order */
    for (j = 0; j < na; j++)
        s += u[j] * y[j];
    return s;
}

static void contact_energy(const GearStepper *s, const GearCore *core, double out[GEAR_N_ENERGY_OUTPUTS])
{
    GearContact *c = (GearContact *)s;   /* the mode's data is a cache: made here when not yet needed */
    const ModeData *md = mode_data(c, &c->mode);
    (void)core;
    if (!md) {
        out[0] = out[1] = out[2] = NAN;
        return;
    }
    out[0] = md->H ? form(c, md->H, c->y) : 0.0;
    out[2] = form(c, md->S, c->y);
    if (!c->balance)
        out[1] = c->dissipated;
    else
        out[1] = c->dissipative ? gear_work_done(&c->work, c->work.theta) - (out[2] - c->stored0) + c->jumps : 0.0;
}

/* ---- the FMU state --------------------------------------------------------------------------- */
/* y (na), the mode (6 + 3 shaft states), huge_state, the heat-flow integral, the jumps of energy_stored,
 * energy_stored(0), the work account (GEAR_WORK_STATE) */
static size_t contact_state_size(const GearStepper *s)
{
    return (size_t)((const GearContact *)s)->na + 13 + GEAR_WORK_STATE;
}

static void contact_save(const GearStepper *s, double *out)
{
    const GearContact *c = (const GearContact *)s;
    int i;
    memcpy(out, c->y, sizeof(double) * (size_t)c->na);
    out += c->na;
    for (i = 0; i < 6; i++)
        out[i] = c->mode.v[i / 3][i % 3];
    for (i = 0; i < 3; i++)
        out[6 + i] = c->mode.shaft[i];
    out[9] = c->huge_state;
    out[10] = c->dissipated;
    out[11] = c->jumps;
    out[12] = c->stored0;
    gear_work_save(&c->work, out + 13);
}

static int contact_load(GearStepper *s, const double *in)
{
    GearContact *c = (GearContact *)s;
    const double *rest = in + c->na;
    Mode mode;
    int i, j;
    for (i = 0; i < 6; i++) {   /* side in {-1, 0, 1}, transmits in {0, 1} (2 with a bound), level in {0, 1} */
        const double v = rest[i];
        if (!(v == 0.0 || v == 1.0 || (i % 3 == 0 && v == -1.0) || (i % 3 == 1 && v == 2.0 && c->bound[i / 3])))
            return -1;
        mode.v[i / 3][i % 3] = (int)v;
    }
    for (i = 0; i < 3; i++) {   /* a frictional shaft +1, -1 or stuck, any other free */
        const double v = rest[6 + i];
        int frictional = 0;
        for (j = 0; j < c->nfrictional; j++)
            frictional |= c->frictional[j] == i;
        if (frictional ? !(v == 1.0 || v == -1.0 || v == STUCK) : v != FREE)
            return -1;
        mode.shaft[i] = (int)v;
    }
    if (!(rest[9] == 0.0 || rest[9] == 1.0) || in[c->na - 1] != 1.0 || gear_work_load(&c->work, rest + 13) != 0)
        return -1;
    memcpy(c->y, in, sizeof(double) * (size_t)c->na);
    c->mode = mode;
    c->huge_state = rest[9] != 0.0;
    c->dissipated = rest[10];
    c->jumps = rest[11];
    c->stored0 = rest[12];
    c->ra_valid = 0;
    c->tau_valid = 0;   /* the torques' slots are taken again at the next step */
    return 0;
}

/* ---- the contact output (ContactStepper.contact_state) --------------------------------------- */
static double contact_flank(const GearStepper *s, int i, double F)
{
    const GearContact *c = (const GearContact *)s;
    if (c->two_sided[i])   /* always closed: the sign of the force tells the flank */
        return F >= 0.0 ? 1.0 : -1.0;
    return c->mode.v[i][1] ? c->mode.v[i][0] : 0.0;
}

/* ---- construction ---------------------------------------------------------------------------- */
static const GearStepperOps OPS = {contact_step, contact_flank, contact_energy, contact_state_size, contact_save,
                                   contact_load, contact_free};

GearStepper *gear_contact_new(const GearCore *g, const GearParameters *p, const GearKernel kern[2],
                              double outputs[GEAR_N_OUTPUTS])
{
    GearContact *c = (GearContact *)calloc(1, sizeof(GearContact));
    GearInitial init;
    double x[2], g0[2];
    int i, j, k, na, ne, start, nq0;
    size_t nn;
    if (!c)
        return NULL;
    c->base.ops = &OPS;
    gear_excitations(p, c->ex);
    ne = g->ne;
    na = ne + 17;
    nn = (size_t)na * na;
    c->ne = ne;
    c->na = na;
    c->simd = g->simd;
    for (i = 0; i < GEAR_LADDERS; i++)
        c->ladders[i].mode = -1;
    c->event_tolerance = p->event_tolerance;
    c->steps_per_mesh_cycle = (int)p->steps_per_mesh_cycle;
    for (i = 0; i < 2; i++) {
        c->half_gap[i] = p->backlash[i] / 2;
        c->two_sided[i] = c->half_gap[i] == 0.0;
        c->bound[i] = p->damping_bound[i] != 0.0 && !c->two_sided[i];   /* with backlash only */
        c->any_ste |= gear_has_ste(&c->ex[i]);
    }
    c->balance = !c->any_ste;
    /* the train and the losses (fracgear.solvers.losses.Losses) */
    memcpy(c->u0, g->u0, sizeof c->u0);
    memcpy(c->W, g->W, sizeof c->W);
    memcpy(c->mass, g->mass, sizeof c->mass);
    c->m_r = g->m_r;
    c->G[0][0] = g->r[0], c->G[0][1] = 0.0;
    c->G[1][0] = -g->r[1], c->G[1][1] = g->r[2];
    c->G[2][0] = 0.0, c->G[2][1] = -g->r[3];
    for (k = 0; k < 3; k++) {
        c->viscous[k] = p->bearing_viscous[k];
        c->coulomb[k] = p->bearing_coulomb[k];
    }
    c->ngears = gear_lossy_gears(p, c->gears);
    for (k = 0; k < 3; k++) {
        int on = c->coulomb[k] > 0.0;
        for (i = 0; i < c->ngears; i++)
            on |= c->gears[i].shaft == k;
        if (on)
            c->frictional[c->nfrictional++] = k;
    }
    for (i = 0; i < c->ngears; i++)
        c->signed_mesh[c->gears[i].mesh] = 1;
    for (i = 0; i < 2; i++)
        c->sign_floor[i] = GEAR_SIGN_FLOOR * p->c[i];
    c->friction = c->nfrictional > 0;
    c->lossy = c->friction || c->viscous[0] > 0.0 || c->viscous[1] > 0.0 || c->viscous[2] > 0.0;
    c->dissipative = c->lossy || c->bound[0] || c->bound[1] || gear_kernel_dissipates(&kern[0], p->c_alpha[0])
                     || gear_kernel_dissipates(&kern[1], p->c_alpha[1]);
    nq0 = c->bound[0] || c->bound[1] ? 12 : 8;
    c->shaft_rows = nq0;
    c->nq = nq0 + 3 * c->nfrictional;
    {
        double **const arrays[N_ARRAYS] = {&c->rates, &c->weights, &c->fel, &c->dbl, &c->Q, &c->A, &c->B, &c->E,
                                           &c->T1, &c->T2, &c->rows, &c->K, &c->KH, &c->Cq, &c->z, &c->z2, &c->y,
                                           &c->ynew, &c->backup};
        const size_t n[N_ARRAYS] = {(size_t)(ne - 4 > 0 ? ne - 4 : 1), (size_t)(ne - 4 > 0 ? ne - 4 : 1),
                                    (size_t)4 * na, (size_t)4 * na, (size_t)NQ_MAX * na, nn, nn, nn, nn, nn,
                                    (size_t)8 * na, (size_t)N_TERMS * na, (size_t)2 * N_TERMS * na, (size_t)NQ_MAX * N_TERMS, (size_t)na,
                                    (size_t)na, (size_t)na, (size_t)na, (size_t)na};
        if (gear_alloc_arrays(N_ARRAYS, arrays, n) != 0
            || !(c->modes = (ModeData **)calloc(N_MODES, sizeof(ModeData *)))) {
            contact_free(&c->base);
            return NULL;
        }
    }
    {   /* H = G' M^-1 G and (M^-1 G)' as fracgear forms them (M^-1 G first) */
        for (i = 0; i < 2; i++)
            for (k = 0; k < 3; k++)
                c->MinvGT[i][k] = c->G[k][i] / g->mass[k];
        for (i = 0; i < 2; i++)
            for (j = 0; j < 2; j++)
                c->H[i][j] = c->G[0][i] * c->MinvGT[j][0] + c->G[1][i] * c->MinvGT[j][1]
                             + c->G[2][i] * c->MinvGT[j][2];
    }
    /* fel: F_el = c g + ca D^alpha g against each flank, g = d -+ b/2, d = delta - off */
    start = 4;
    for (i = 0; i < 2; i++) {
        const double ca = p->c_alpha[i], stiff = p->c[i] + ca * kern[i].spring;
        c->phi0[i] = start;
        c->nphi[i] = kern[i].n;
        for (j = 0; j < 2; j++) {
            double *row = c->fel + (size_t)(2 * i + j) * na;
            const double side = j == 0 ? 1.0 : -1.0;
            row[i] = stiff;
            row[OFF(c) + i] = -stiff;
            row[na - 1] = -stiff * side * c->half_gap[i];
            row[G0(c) + i] = -ca * kern[i].spring;
            row[2 + i] = ca * kern[i].dashpot;
            row[RATE(c) + i] = -ca * kern[i].dashpot;
            for (k = 0; k < kern[i].n; k++)
                row[start + k] = ca * kern[i].weights[k];
            row = c->dbl + (size_t)(2 * i + j) * na;   /* 2 c g */
            row[i] = 2.0 * p->c[i];
            row[OFF(c) + i] = -2.0 * p->c[i];
            row[na - 1] = -2.0 * p->c[i] * side * c->half_gap[i];
        }
        for (k = 0; k < kern[i].n; k++) {
            c->rates[start - 4 + k] = kern[i].rates[k];
            c->weights[start - 4 + k] = kern[i].weights[k];
        }
        c->c_el[i] = p->c[i];
        c->ca_el[i] = ca;
        c->spring[i] = kern[i].spring;
        c->dashpot[i] = kern[i].dashpot;
        start += kern[i].n;
    }
    {   /* the bounds the pieces are cut by (ContactStepper._build_bounds) */
        double top[2], kk[2], damping[2], w, b, mech, drag = 0.0;
        c->backlash = !(c->two_sided[0] && c->two_sided[1]);
        c->events_possible = c->backlash || c->friction || c->ex[0].dbl > 0.0 || c->ex[1].dbl > 0.0;
        for (i = 0; i < 2; i++) {
            double sum = 0.0;
            for (k = 0; k < kern[i].n; k++)
                sum += kern[i].weights[k];
            c->stiff_hf[i] = p->c[i] + p->c_alpha[i] * (kern[i].spring + sum);
            top[i] = fmax(c->ex[i].factors[0], c->ex[i].factors[1]);
            /* a mesh with a damping bound: the stiffer of its element and the bounded mode's 2 c */
            kk[i] = top[i] * (c->bound[i] ? fmax(c->stiff_hf[i], 2.0 * p->c[i]) : c->stiff_hf[i]);
            damping[i] = top[i] * p->c_alpha[i] * kern[i].dashpot;
        }
        w = frequency(c, kk);
        b = fmax(fabs(c->H[0][0] * damping[0]) + fabs(c->H[0][1] * damping[1]),
                 fabs(c->H[1][0] * damping[0]) + fabs(c->H[1][1] * damping[1]));
        for (k = 0; k < 3; k++)   /* the viscous bearings */
            drag = k == 0 ? c->viscous[0] / g->mass[0] : fmax(drag, c->viscous[k] / g->mass[k]);
        b += drag * 3.0;
        mech = 0.5 * (b + sqrt(b * b + 4.0 * w * w));
        c->rho = mech;
        for (k = 0; k < ne - 4; k++)
            c->rho = fmax(c->rho, c->rates[k]);
        c->worst_rate = 0.0;
        if (c->backlash || c->friction) {   /* the fastest mode: every flank transmitting, bounded or not */
            double fastest = 0.0;
            int a, d;
            for (a = 0; a <= c->bound[0]; a++)
                for (d = 0; d <= c->bound[1]; d++) {
                    const int doubled[2] = {a, d};
                    fastest = fmax(fastest, natural(c, top, doubled));
                }
            c->worst_rate = GEAR_PIECES_PER_PERIOD * fastest / GEAR_TWO_PI;
        }
    }
    /* Q: d_i, F_el of both flanks, the drivers' angles u0 theta_r + W delta; with a damping bound F_el - 2 c g
     * of both flanks; per frictional shaft omega_k and two rows that each mode fills (its break-away rows) */
    for (i = 0; i < 2; i++) {
        c->Q[(size_t)i * na + i] = 1.0;
        c->Q[(size_t)i * na + OFF(c) + i] = -1.0;
        memcpy(c->Q + (size_t)(2 + 2 * i) * na, c->fel + (size_t)(2 * i) * na, sizeof(double) * (size_t)2 * na);
        c->Q[(size_t)(6 + i) * na] = c->W[c->ex[i].shaft][0];
        c->Q[(size_t)(6 + i) * na + 1] = c->W[c->ex[i].shaft][1];
        c->Q[(size_t)(6 + i) * na + THR(c)] = c->u0[c->ex[i].shaft];
    }
    if (nq0 > 8)
        for (k = 0; k < 4 * na; k++)
            c->Q[(size_t)8 * na + k] = c->fel[k] - c->dbl[k];
    for (j = 0; j < c->nfrictional; j++)
        speed_row(c, c->frictional[j], c->Q + (size_t)(c->shaft_rows + 3 * j) * na);
    /* the initial state: the relaxed element, F(0) = s c g0, the flank with g0 != 0 transmits */
    gear_initial(p, &init);
    c->y[0] = init.delta0[0];
    c->y[1] = init.delta0[1];
    c->y[2] = init.v0[0];
    c->y[3] = init.v0[1];
    c->y[THR(c)] = p->theta0[0] - driver(c, 0, init.delta0[0], init.delta0[1]);
    c->y[OMR(c)] = (g->u0[0] * (g->mass[0] * p->omega0[0]) + g->u0[1] * (g->mass[1] * p->omega0[1])
                    + g->u0[2] * (g->mass[2] * p->omega0[2])) / g->m_r;
    for (i = 0; i < 2; i++) {
        const GearExcitation *m = &c->ex[i];
        double d;
        x[i] = gear_position(m, c->u0[m->shaft] * c->y[THR(c)] + driver(c, m->shaft, c->y[0], c->y[1]));
        c->y[OFF(c) + i] = gear_error(m, x[i]);
        d = c->y[i] - c->y[OFF(c) + i];
        if (c->two_sided[i])
            g0[i] = d;
        else
            g0[i] = (d > 0.0 ? 1.0 : (d < 0.0 ? -1.0 : 0.0)) * (fabs(d) - c->half_gap[i] > 0.0 ? fabs(d) - c->half_gap[i] : 0.0);
        c->y[G0(c) + i] = g0[i];
        if (c->two_sided[i])
            c->mode.v[i][0] = g0[i] >= 0.0 || !c->signed_mesh[i] ? 1 : -1;
        else
            c->mode.v[i][0] = g0[i] > 0.0 ? 1 : (g0[i] < 0.0 ? -1 : 0);
        c->mode.v[i][1] = c->two_sided[i] || g0[i] != 0.0;
        c->mode.v[i][2] = gear_level(m, x[i]);
    }
    for (k = 0; k < 3; k++) {   /* the shaft states: the direction of motion, stuck at rest; free */
        c->mode.shaft[k] = FREE;
        for (j = 0; j < c->nfrictional; j++)
            if (c->frictional[j] == k)
                c->mode.shaft[k] = p->omega0[k] > 0.0 ? 1 : (p->omega0[k] < 0.0 ? -1 : STUCK);
    }
    c->y[na - 1] = 1.0;
    {   /* the spring part s c g0 through the transmitting flank */
        double F[2];
        for (i = 0; i < 2; i++)
            F[i] = c->mode.v[i][1] ? c->ex[i].factors[c->mode.v[i][2]] * p->c[i] * g0[i] : 0.0;
        outputs_of(c, g, F, outputs);
    }
    {   /* the energy account: energy_stored(0), the angles now */
        const ModeData *md = mode_data(c, &c->mode);
        if (!md) {
            contact_free(&c->base);
            return NULL;
        }
        c->stored0 = form(c, md->S, c->y);
        memcpy(c->work.theta, outputs, sizeof c->work.theta);
    }
    return &c->base;
}
