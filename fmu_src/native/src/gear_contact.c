/* The nonlinear mesh: backlash with contact loss and a force limit, a rectangular mesh-stiffness
 * wave and a static transmission error, stepped by the memory solver with mesh events. A port of
 * fracgear.solvers.contact.ContactStepper (docs/model.md, "Mesh nonlinearity"), step for step the
 * same algorithm, so that the events fall in the same pieces. Uses gear_linalg.c, gear_mesh.c (the
 * excitation) and gear_core.c (geometry, kernels, initial state), beside gear_linear.c:
 *
 * Augmented state y = (e (ne), off (2), off' (2), off'' (2), tau (3), g0 (2), 1): e = (delta, v,
 * phi_1, phi_2) as in gear_linear.c, off the transmission error, off' its rate, off'' (held) its
 * second derivative over the internal step (aimed at the predicted end value), g0 the contact
 * deflection at t = 0. A mode is (side, transmits, stiffness level) per mesh; within a mode
 * the system is linear, d/dt y = A(mode) y, and a piece of h/2^level advances exactly with
 * expm(A key/2^level) (key = h rounded to 9 digits, first-order corrected to h), cached as in
 * ContactStepper: per (mode, key) a ladder of the levels in use (GEAR_LADDERS), and the corrected
 * propagators per (mode, level, h) (GEAR_CORRECTED), least recently used replaced. A step makes
 * 2^L0 pieces (L0: the start level from the roll advance); a piece whose end is in another mode is
 * split in two halves, down to the level of the event tolerance, where it is accepted with the new
 * mode. The rigid mode advances in
 * closed form as in gear_linear.c.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "gear_constants.h"
#include "gear_contact.h"
#include "gear_linalg.h"

/* per mesh: side (1 front flank, 0 apart, -1 back flank), transmits (0/1), stiffness level (0/1) */
typedef struct {
    int v[2][3];
} Mode;

/* the rows of y -> y(t + h/2^level) for e, off, off' (PROP(c) x na), kept transposed (na x PROP(c)
 * row-major: column j of the rows contiguous) for gear_axpy_matvec */
typedef struct {       /* exp(A(mode) key/2^level) for the levels in use */
    int mode;          /* mode code (mode_code); -1: empty */
    double key;
    unsigned long used;
    int valid[GEAR_MAX_LEVEL + 1];
    double *E[GEAR_MAX_LEVEL + 1];   /* kept allocated when the ladder is reused */
} Ladder;

typedef struct {       /* E + (h - key)/2^level E A for one exact step h */
    int mode, level;
    double h;
    unsigned long used;
    double *P;         /* NULL: empty */
} Corrected;

typedef struct {
    GearStepper base;  /* first: the interface (gear_core.h) */
    GearExcitation ex[2];
    double half_gap[2];
    int two_sided[2];  /* backlash 0: the linear two-sided mesh */
    int any_ste;
    int ne, na;        /* na = ne + 12 */
    double event_tolerance;
    int steps_per_mesh_cycle;
    double H[2][2];    /* G' M^-1 G */
    double MinvGT[2][3];
    int phi0[2], nphi[2];   /* the kernel states of mesh i: y[phi0[i] .. phi0[i] + nphi[i] - 1] */
    double *rates;     /* the kernel rates, in the order of y[4 .. ne - 1] */
    double *fel;       /* 4 x na: F_el of mesh i against the front (row 2 i) or back (2 i + 1) flank */
    double *Q;         /* 8 x na: event quantities d_1, d_2, F_el (the rows of fel), W delta of the drivers */
    double *A, *B, *E; /* na x na scratch: a generator, a scaled copy / product, its exponential */
    Ladder ladders[GEAR_LADDERS];
    Corrected corrected[GEAR_CORRECTED];
    unsigned long clock;
    /* the dynamic state; ynew: scratch of a piece; backup: y at the start of a step */
    double *y, *ynew, *backup;
    double theta_r, omega_r;
    Mode mode;
    int huge_state;    /* the outputs reached GEAR_HUGE: one piece per step, no events */
} GearContact;

#define OFF(c) ((c)->ne)
#define RATE(c) ((c)->ne + 2)
#define CURV(c) ((c)->ne + 4)
#define TAU(c) ((c)->ne + 6)
#define G0(c) ((c)->ne + 9)
#define PROP(c) ((c)->ne + 4)   /* the propagated rows: e, off, off' */

/* ---- memory ---------------------------------------------------------------------------------- */
#define N_ARRAYS 9   /* rates, fel, Q, A, B, E, y, ynew, backup */

/* the stepper with its caches and arrays (destroy of the interface) */
static void contact_free(GearStepper *s)
{
    GearContact *c = (GearContact *)s;
    double **const arrays[N_ARRAYS] = {&c->rates, &c->fel, &c->Q, &c->A, &c->B, &c->E, &c->y, &c->ynew,
                                       &c->backup};
    int i, k;
    for (i = 0; i < GEAR_LADDERS; i++)
        for (k = 0; k <= GEAR_MAX_LEVEL; k++)
            free(c->ladders[i].E[k]);
    for (i = 0; i < GEAR_CORRECTED; i++)
        free(c->corrected[i].P);
    gear_free_arrays(N_ARRAYS, arrays);
    free(c);
}

/* ---- the system ------------------------------------------------------------------------------ */
/* W[shaft] . (x0, x1) */
static double driver(const GearCore *g, int shaft, double x0, double x1)
{
    return g->W[shaft][0] * x0 + g->W[shaft][1] * x1;
}

/* the transmitted forces F = s F_el of the flank in `mode` (0 where the mesh does not transmit) */
static void forces(const GearContact *c, const Mode *mode, const double *y, double F[2])
{
    int i;
    for (i = 0; i < 2; i++) {
        const double *row = c->fel + (size_t)(2 * i + (mode->v[i][0] > 0 ? 0 : 1)) * c->na;
        const double s = c->ex[i].factors[mode->v[i][2]];
        double sum = 0.0;
        int k;
        if (mode->v[i][1])
            for (k = 0; k < c->na; k++)
                sum += s * row[k] * y[k];
        F[i] = sum;
    }
}

/* d/dt y = A y in `mode` (rows of the constant slots are 0); A is na x na */
static void generator(const GearContact *c, const Mode *mode, double *A)
{
    const int na = c->na;
    int i, k, j;
    memset(A, 0, sizeof(double) * (size_t)na * na);
    A[2] = A[(size_t)na + 3] = 1.0;   /* delta' = v */
    for (i = 0; i < 2; i++) {
        if (!mode->v[i][1])
            continue;
        {
            const double *row = c->fel + (size_t)(2 * i + (mode->v[i][0] > 0 ? 0 : 1)) * na;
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
    for (i = 0; i < 2; i++) {   /* off' = off' and off'' = off'' (held) */
        A[(size_t)(OFF(c) + i) * na + RATE(c) + i] = 1.0;
        A[(size_t)(RATE(c) + i) * na + CURV(c) + i] = 1.0;
    }
}

static int mode_code(const Mode *mode)
{
    const int (*v)[3] = mode->v;
    return ((v[0][0] + 1) * 4 + v[0][1] * 2 + v[0][2]) + 12 * ((v[1][0] + 1) * 4 + v[1][1] * 2 + v[1][2]);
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
    return victim;
}

/* rows of y -> y(t + h/2^level) for e, off and off' in `mode` (ContactStepper._propagator: per
 * (mode, key) a ladder of levels, corrected to first order in h - key when h is off the 9-digit grid);
 * NULL when out of memory */
static const double *propagator(GearContact *c, const Mode *mode, int level, double h)
{
    const int na = c->na, rows = PROP(c);
    const size_t nn = (size_t)na * na, nr = (size_t)rows * na;
    const int code = mode_code(mode);
    const double key = gear_step_key(h);
    Corrected *victim = NULL;
    Ladder *l;
    double *E;
    int i, j, q;
    if (h != key)
        for (i = 0; i < GEAR_CORRECTED; i++) {
            Corrected *p = &c->corrected[i];
            if (p->P && p->mode == code && p->level == level && p->h == h) {
                p->used = ++c->clock;
                return p->P;
            }
            if (!victim || (victim->P && (!p->P || p->used < victim->used)))
                victim = p;
        }
    l = ladder(c, code, key);
    if (!l->valid[level]) {
        const double dt = ldexp(key, -level);
        size_t k;
        if (!l->E[level] && !(l->E[level] = (double *)malloc(sizeof(double) * nr)))
            return NULL;
        generator(c, mode, c->A);
        for (k = 0; k < nn; k++)
            c->B[k] = c->A[k] * dt;
        if (gear_expm(na, c->B, c->E) != 0)
            return NULL;
        for (i = 0; i < rows; i++)          /* kept transposed: column j of the rows contiguous */
            for (j = 0; j < na; j++)
                l->E[level][(size_t)j * rows + i] = c->E[(size_t)i * na + j];
        l->valid[level] = 1;
    }
    E = l->E[level];
    if (h == key)
        return E;
    if (!victim->P && !(victim->P = (double *)malloc(sizeof(double) * nr)))
        return NULL;
    {   /* E + (h - key)/2^level E A; each sum over q in ascending order */
        const double dh = ldexp(h - key, -level);
        double *row = c->B;
        generator(c, mode, c->A);
        for (i = 0; i < rows; i++) {
            for (j = 0; j < na; j++)
                row[j] = 0.0;
            for (q = 0; q < na; q++) {
                const double *a = c->A + (size_t)q * na;
                const double eq = E[(size_t)q * rows + i];
                if (eq != 0.0)
                    for (j = 0; j < na; j++)
                        row[j] += eq * a[j];
            }
            for (j = 0; j < na; j++)
                victim->P[(size_t)j * rows + i] = E[(size_t)j * rows + i] + dh * row[j];
        }
    }
    victim->mode = code;
    victim->level = level;
    victim->h = h;
    victim->used = ++c->clock;
    return victim->P;
}

/* ---- events ---------------------------------------------------------------------------------- */
/* the mode y is in (ContactStepper._classify) */
static void classify(const GearCore *g, const GearContact *c, const double *y, double theta_r,
                     Mode *mode)
{
    double q[8];
    int i;
    for (i = 0; i < 8; i++)
        q[i] = gear_dot(c->na, c->Q + (size_t)i * c->na, y);
    for (i = 0; i < 2; i++) {
        const GearExcitation *m = &c->ex[i];
        int side, transmits;
        if (c->two_sided[i]) {
            side = 1;
            transmits = 1;
        } else if (q[i] > c->half_gap[i]) {
            side = 1;
            transmits = q[2 + 2 * i] >= 0.0;
        } else if (q[i] < -c->half_gap[i]) {
            side = -1;
            transmits = q[3 + 2 * i] <= 0.0;
        } else {
            side = 0;
            transmits = 0;
        }
        mode->v[i][0] = side;
        mode->v[i][1] = transmits;
        mode->v[i][2] = m->dbl > 0.0 ? gear_level(m, gear_position(m, g->u0[m->shaft] * theta_r + q[6 + i])) : 0;
    }
}

/* internal steps 2^level per step: a roll advance of half a stiffness zone or 1/steps_per_mesh_cycle
 * of a cycle at most (ContactStepper._start_level) */
static int start_level(const GearCore *g, const GearContact *c, double h, double f)
{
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
        speed = fabs(g->u0[sh] * c->omega_r + driver(g, sh, c->y[2], c->y[3])) + fabs(g->u0[sh] * f) * h;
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

/* off' the rate of e now, off'' such that off reaches e at the roll position predicted for t + dt
 * from theta, omega and the acceleration now (ContactStepper._aim_error) */
static void aim_error(const GearCore *g, GearContact *c, double f, double dt)
{
    double *y = c->y, F[2], acc[2];
    int i;
    forces(c, &c->mode, y, F);
    for (i = 0; i < 2; i++)
        acc[i] = -(c->H[i][0] * F[0] + c->H[i][1] * F[1])
                 + (c->MinvGT[i][0] * y[TAU(c)] + c->MinvGT[i][1] * y[TAU(c) + 1] + c->MinvGT[i][2] * y[TAU(c) + 2]);
    for (i = 0; i < 2; i++) {
        const GearExcitation *m = &c->ex[i];
        const int sh = m->shaft;
        double theta, omega, alpha, target, rate;
        if (!gear_has_ste(m))
            continue;
        theta = g->u0[sh] * c->theta_r + driver(g, sh, y[0], y[1]);
        omega = g->u0[sh] * c->omega_r + driver(g, sh, y[2], y[3]);
        alpha = g->u0[sh] * f + driver(g, sh, acc[0], acc[1]);
        target = gear_error(m, gear_position(m, theta + dt * omega + 0.5 * dt * dt * alpha));
        rate = gear_error_slope(m, gear_position(m, theta)) * m->teeth * omega / GEAR_TWO_PI;
        y[RATE(c) + i] = rate;
        y[CURV(c) + i] = 2.0 * (target - y[OFF(c) + i] - rate * dt) / (dt * dt);
    }
}

/* ---- stepping -------------------------------------------------------------------------------- */
/* advance by h/2^level; on a mode change inside, bisect down to `deepest` (ContactStepper._piece);
 * 0, or -1 when out of memory */
static int piece(const GearCore *g, GearContact *c, double h, int level, int deepest, double f)
{
    const double dt = ldexp(h, -level);
    const int na = c->na, rows = PROP(c);
    const double *P;
    double theta_r, *swap;
    Mode mode;
    int i;
    if (c->any_ste)
        aim_error(g, c, f, dt);
    P = propagator(c, &c->mode, level, h);
    if (!P)
        return -1;
    for (i = 0; i < rows; i++)
        c->ynew[i] = 0.0;
    gear_axpy_matvec(rows, na, P, c->y, c->ynew);
    memcpy(c->ynew + rows, c->y + rows, sizeof(double) * (size_t)(na - rows));
    theta_r = c->theta_r + dt * c->omega_r + 0.5 * dt * dt * f;
    classify(g, c, c->ynew, theta_r, &mode);
    if (memcmp(&mode, &c->mode, sizeof mode) == 0 || level >= deepest || !isfinite(c->ynew[0])) {
        swap = c->y;
        c->y = c->ynew;
        c->ynew = swap;
        c->theta_r = theta_r;
        c->omega_r = c->omega_r + dt * f;
        c->mode = mode;
        return 0;
    }
    if (piece(g, c, h, level + 1, deepest, f) != 0)
        return -1;
    return piece(g, c, h, level + 1, deepest, f);
}

/* the ten outputs with the transmitted forces F (ContactStepper._write_outputs, Stepper._angles) */
static void outputs_of(const GearCore *g, const GearContact *c, const double F[2], double *out)
{
    const double *y = c->y;
    int k;
    out[0] = c->theta_r + driver(g, 0, y[0], y[1]);
    out[1] = (g->r[0] * out[0] - y[0]) / g->r[1];
    out[2] = (g->r[2] * out[1] - y[1]) / g->r[3];
    for (k = 0; k < 3; k++)
        out[3 + k] = g->u0[k] * c->omega_r + driver(g, k, y[2], y[3]);
    out[6] = y[0];
    out[7] = y[1];
    out[8] = F[0];
    out[9] = F[1];
}

static int contact_step(GearStepper *s, const GearCore *g, double h, const double tau[3], double f,
                        double outputs[GEAR_N_OUTPUTS])
{
    GearContact *c = (GearContact *)s;
    const double theta_r = c->theta_r, omega_r = c->omega_r;
    const Mode mode = c->mode;
    double out[GEAR_N_OUTPUTS], F[2], *swap;
    int huge, level, deepest, i, rc = 0;
    unsigned long long k, pieces;
    memcpy(c->backup, c->y, sizeof(double) * (size_t)c->na);
    for (i = 0; i < 3; i++)
        c->y[TAU(c) + i] = tau[i];
    /* expected overflow near the float range (torques or a state left by them): one piece, no events */
    huge = !(fabs(tau[0]) + fabs(tau[1]) + fabs(tau[2]) < GEAR_HUGE) || c->huge_state;
    level = huge ? 0 : start_level(g, c, h, f);
    if (ldexp(1.0, level) > GEAR_MAX_PIECES)
        return 2;   /* nothing changed but the torque slots, which every step rewrites */
    deepest = 0;
    if (!huge && h > c->event_tolerance) {
        const double d = ceil(log2(h / c->event_tolerance));
        deepest = d < GEAR_MAX_LEVEL ? (int)d : GEAR_MAX_LEVEL;
    }
    pieces = 1ULL << level;
    for (k = 0; k < pieces && rc == 0; k++)
        rc = piece(g, c, h, level, level > deepest ? level : deepest, f);
    if (rc == 0) {
        forces(c, &c->mode, c->y, F);
        outputs_of(g, c, F, out);
        for (i = 0; i < GEAR_N_OUTPUTS && rc == 0; i++)
            if (!isfinite(out[i]))
                rc = 1;
        for (i = 0; i < c->na && rc == 0; i++)
            if (!isfinite(c->y[i]))
                rc = 1;
    }
    if (rc != 0) {   /* the state as it was */
        swap = c->y;
        c->y = c->backup;
        c->backup = swap;
        c->theta_r = theta_r;
        c->omega_r = omega_r;
        c->mode = mode;
        return rc;
    }
    c->huge_state = 0;
    for (i = 0; i < GEAR_N_OUTPUTS; i++)
        c->huge_state |= !(fabs(out[i]) < GEAR_HUGE);
    memcpy(outputs, out, sizeof out);
    return 0;
}

/* ---- the FMU state --------------------------------------------------------------------------- */
/* y (na), theta_r, omega_r, the mode (6), huge_state */
static size_t contact_state_size(const GearStepper *s)
{
    return (size_t)((const GearContact *)s)->na + 9;
}

static void contact_save(const GearStepper *s, double *out)
{
    const GearContact *c = (const GearContact *)s;
    int i;
    memcpy(out, c->y, sizeof(double) * (size_t)c->na);
    out += c->na;
    out[0] = c->theta_r;
    out[1] = c->omega_r;
    for (i = 0; i < 6; i++)
        out[2 + i] = c->mode.v[i / 3][i % 3];
    out[8] = c->huge_state;
}

static int contact_load(GearStepper *s, const double *in)
{
    GearContact *c = (GearContact *)s;
    const double *rest = in + c->na;
    Mode mode;
    int i;
    for (i = 0; i < 6; i++) {   /* side in {-1, 0, 1}, transmits and level in {0, 1} */
        const double v = rest[2 + i];
        if (!(v == 0.0 || v == 1.0 || (i % 3 == 0 && v == -1.0)))
            return -1;
        mode.v[i / 3][i % 3] = (int)v;
    }
    if (!(rest[8] == 0.0 || rest[8] == 1.0) || in[c->na - 1] != 1.0)
        return -1;
    memcpy(c->y, in, sizeof(double) * (size_t)c->na);
    c->theta_r = rest[0];
    c->omega_r = rest[1];
    c->mode = mode;
    c->huge_state = rest[8] != 0.0;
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
static const GearStepperOps OPS = {contact_step, contact_flank, contact_state_size, contact_save, contact_load,
                                   contact_free};

GearStepper *gear_contact_new(const GearCore *g, const GearParameters *p, const GearKernel kern[2],
                              double outputs[GEAR_N_OUTPUTS])
{
    GearContact *c = (GearContact *)calloc(1, sizeof(GearContact));
    GearInitial init;
    double x[2], g0[2];
    int i, j, k, na, ne, start;
    size_t nn;
    if (!c)
        return NULL;
    c->base.ops = &OPS;
    gear_excitations(p, c->ex);
    ne = g->ne;
    na = ne + 12;
    nn = (size_t)na * na;
    c->ne = ne;
    c->na = na;
    for (i = 0; i < GEAR_LADDERS; i++)
        c->ladders[i].mode = -1;
    c->event_tolerance = p->event_tolerance;
    c->steps_per_mesh_cycle = (int)p->steps_per_mesh_cycle;
    for (i = 0; i < 2; i++) {
        c->half_gap[i] = p->backlash[i] / 2;
        c->two_sided[i] = c->half_gap[i] == 0.0;
        c->any_ste |= gear_has_ste(&c->ex[i]);
    }
    {
        double **const arrays[N_ARRAYS] = {&c->rates, &c->fel, &c->Q, &c->A, &c->B, &c->E, &c->y, &c->ynew,
                                           &c->backup};
        const size_t n[N_ARRAYS] = {(size_t)(ne - 4 > 0 ? ne - 4 : 1), (size_t)4 * na, (size_t)8 * na, nn, nn, nn,
                                    (size_t)na, (size_t)na, (size_t)na};
        if (gear_alloc_arrays(N_ARRAYS, arrays, n) != 0) {
            contact_free(&c->base);
            return NULL;
        }
    }
    {   /* H = G' M^-1 G and (M^-1 G)' as fracgear forms them (M^-1 G first) */
        const double *r = g->r;
        const double G[3][2] = {{r[0], 0.0}, {-r[1], r[2]}, {0.0, -r[3]}};
        for (i = 0; i < 2; i++)
            for (k = 0; k < 3; k++)
                c->MinvGT[i][k] = G[k][i] / g->mass[k];
        for (i = 0; i < 2; i++)
            for (j = 0; j < 2; j++)
                c->H[i][j] = G[0][i] * c->MinvGT[j][0] + G[1][i] * c->MinvGT[j][1] + G[2][i] * c->MinvGT[j][2];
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
        }
        for (k = 0; k < kern[i].n; k++)
            c->rates[start - 4 + k] = kern[i].rates[k];
        start += kern[i].n;
    }
    for (i = 0; i < 2; i++) {   /* Q: d_i, F_el of both flanks, W delta of the driver */
        c->Q[(size_t)i * na + i] = 1.0;
        c->Q[(size_t)i * na + OFF(c) + i] = -1.0;
        memcpy(c->Q + (size_t)(2 + 2 * i) * na, c->fel + (size_t)(2 * i) * na, sizeof(double) * (size_t)2 * na);
        c->Q[(size_t)(6 + i) * na] = g->W[c->ex[i].shaft][0];
        c->Q[(size_t)(6 + i) * na + 1] = g->W[c->ex[i].shaft][1];
    }
    /* the initial state: the relaxed element, F(0) = s c g0, the flank with g0 != 0 transmits */
    gear_initial(p, &init);
    c->y[0] = init.delta0[0];
    c->y[1] = init.delta0[1];
    c->y[2] = init.v0[0];
    c->y[3] = init.v0[1];
    c->theta_r = p->theta0[0] - driver(g, 0, init.delta0[0], init.delta0[1]);
    c->omega_r = (g->u0[0] * (g->mass[0] * p->omega0[0]) + g->u0[1] * (g->mass[1] * p->omega0[1])
                  + g->u0[2] * (g->mass[2] * p->omega0[2])) / g->m_r;
    for (i = 0; i < 2; i++) {
        const GearExcitation *m = &c->ex[i];
        double d;
        x[i] = gear_position(m, g->u0[m->shaft] * c->theta_r + driver(g, m->shaft, c->y[0], c->y[1]));
        c->y[OFF(c) + i] = gear_error(m, x[i]);
        d = c->y[i] - c->y[OFF(c) + i];
        if (c->two_sided[i])
            g0[i] = d;
        else
            g0[i] = (d > 0.0 ? 1.0 : (d < 0.0 ? -1.0 : 0.0)) * (fabs(d) - c->half_gap[i] > 0.0 ? fabs(d) - c->half_gap[i] : 0.0);
        c->y[G0(c) + i] = g0[i];
        c->mode.v[i][0] = c->two_sided[i] || g0[i] > 0.0 ? 1 : (g0[i] < 0.0 ? -1 : 0);
        c->mode.v[i][1] = c->two_sided[i] || g0[i] != 0.0;
        c->mode.v[i][2] = gear_level(m, x[i]);
    }
    c->y[na - 1] = 1.0;
    {   /* the spring part s c g0 through the transmitting flank */
        double F[2];
        for (i = 0; i < 2; i++)
            F[i] = c->mode.v[i][1] ? c->ex[i].factors[c->mode.v[i][2]] * p->c[i] * g0[i] : 0.0;
        outputs_of(g, c, F, outputs);
    }
    return &c->base;
}
