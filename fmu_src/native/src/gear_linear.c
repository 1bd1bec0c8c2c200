/* The memory solver of the linear mesh, as fracgear.solvers.memory.MemoryStepper: the augmented
 * system of the elastic state and its exact step (see gear_linear.h). Uses gear_linalg.c and
 * gear_core.c (geometry, kernels, rigid acceleration, initial state).
 *
 * The elastic state e = (delta (2), v = delta' (2), phi_1 (n1), phi_2 (n2)) obeys
 *   delta' = v,  v' = G' M^-1 (tau - G F),  phi_ij' = -z_ij phi_ij + v_i,
 *   F_i = c_i delta_i + ca_i [spring_i (delta_i - delta0_i) + dashpot_i v_i + sum_j w_ij phi_ij],
 * that is e' = A e + B u with u = (tau, delta0) held over a step. The rigid mode advances in closed
 * form with the exact h.
 *
 * The modal form (MemoryStepper._build_modes): A is balanced (D^-1 A D, powers of 2, as scipy's
 * matrix_balance without permutation) and diagonalised once, A = V Lambda V^-1 with V = D Vb from
 * the unit-norm eigenvectors Vb of the balanced matrix; the state is kept in modal coordinates
 * z = V^-1 e, which advance elementwise and exactly for any h:
 *   z <- e^{lambda h} z + expm1(lambda h) Lambda^-1 V^-1 B u,
 * expm1 keeping full relative accuracy for the slow kernel modes (|lambda h| down to ~1e-11): for a
 * real lambda e^{lambda h} = 1 + expm1(lambda h); for a pair a + ib, e^{ah} (cos bh + i sin bh) and
 * expm1(lambda h) = expm1(ah) cos bh - 2 sin^2(bh/2) + i e^{ah} sin bh. The factors are kept per exact
 * h in an LRU cache, so a new step size costs ne expm1 and no matrix exponential. The decomposition
 * gets one Newton step (gear_eigen_refine) after the QR iteration. The outputs are Re(L V z) plus
 * the rigid and delta0 parts. A is real: the modes of a complex pair are conjugate, so only the
 * member with Im lambda > 0 is kept (its z as two doubles) and counted twice in the outputs (2 Re).
 * Where the balanced eigenvectors are ill-conditioned (1-norm condition number above
 * GEAR_MODAL_CONDITION_LIMIT, MemoryStepper.MODAL_CONDITION_LIMIT), an eigenvalue is 0 or the QR
 * iteration does not converge, the stepper takes the matrix-exponential path instead:
 *
 * s = (e, tau, delta0) advances exactly: e_new = P(h) s with P(h) = expm(Aug h)[:ne]. Propagator
 * reuse: key = h rounded to 9 significant digits, one expm per key, and the step uses P(key) +
 * (h - key) dP/dh(key) with dP/dh = Aug[:ne] expm(Aug key) (P(key) itself when h == key), formed
 * once per exact h, so a step is one matrix-vector product, results are continuous in h and a
 * replay is bit-identical (the propagator depends on h alone).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "gear_constants.h"
#include "gear_linalg.h"
#include "gear_linear.h"

/* expm-derived maps kept per instance, per 9-digit key (LRU); the native FMU's own bound, as the
 * cache sizes do not change results: an entry dropped is computed again to the same bits */
#define MAP_CACHE_SIZE 8

/* an entry of the two LRU caches: of the maps per 9-digit key (cache), of the propagators per
 * exact step size (steps) */
typedef struct {
    double key;       /* cache: h rounded to 9 digits; steps: the exact h; 0: empty */
    unsigned long used;
    double *PT;       /* N x ne row-major, column j of P contiguous (vectorised axpy); cache: P(key)^T;
                       * steps: (P(key) + (h - key) dP/dh(key))^T */
    double *dPT;      /* cache: (dP/dh)(key)^T, N x ne; steps: NULL */
} GearMap;

typedef struct {
    GearStepper base;  /* first: the interface (gear_core.h) */
    int ne;            /* elastic state dimension 4 + n1 + n2 */
    GearSimd simd;     /* the products' vector instructions (the core's) */
    int N;             /* augmented dimension ne + 5: (e, tau (3), delta0 (2)) */
    double *aug;       /* N x N row-major */
    double *fcoef;     /* 2 x N: F_i = fcoef_i . s */
    GearMap cache[MAP_CACHE_SIZE];       /* the expm path only */
    GearMap steps[GEAR_STEP_CACHE_SIZE]; /* per exact h: the propagator, or in the modal form the
                                          * factors (e^{lambda h} (ne), expm1(lambda h) (ne)) in PT */
    GearMap *last;     /* the propagator or factors of the previous step (no lookup while h repeats) */
    unsigned long clock;
    double *work;      /* N: scratch for the next state */
    /* the modal form (modal != 0). Modal layout of ne doubles: the nr real modes, then per complex
     * pair (Re, Im) of the member with Im lambda > 0 */
    int modal;
    int nr;
    double condition;  /* 1-norm condition number of the balanced eigenvectors (the decision) */
    double *lam;       /* ne: the eigenvalues in the modal layout */
    double *VinvB;     /* ne x 5 row-major: Lambda^-1 V^-1 B, the inputs u = (tau, delta0) in modal
                        * coordinates over lambda */
    double *OT;        /* ne x 10: the output map L V transposed (2 Re and -2 Im columns for a pair) */
    double *gu;        /* ne: Lambda^-1 V^-1 B u of the torques gu_tau (and delta0) */
    double *cu;        /* ne: expm1(lambda h) gu for the step size of last (valid: cu_valid) */
    double gu_tau[3];
    int gu_valid, cu_valid;
    double F0[2];      /* the delta0 part of the forces, -ca spring delta0 */
    /* the dynamic state: the expm path s (N: e, tau, delta0), the modal form z (ne) and delta0 */
    double *s;
    double *zbuf;      /* 2 ne: the one allocation of z and znew, its two halves */
    double *z, *znew;  /* ne: the modal state and scratch, a half of zbuf each; a step swaps them, so
                        * after an odd number of steps z is the second half (never free z) */
    double delta0[2];
    double theta_r, omega_r;
    /* the energy account (MemoryStepper.energy): the elements' stored energy and dissipation as
     * quadratic forms of e, the kinetic energy of (omega_r, v); in the modal form e = VR z (VRT: ne x ne,
     * row k the column of mode k in the modal layout, 2 Re and -2 Im for a pair) */
    double *VRT;
    double *stored_phi, *heat_phi;   /* ne: ca w_j and ca w_j z_j on phi_j (0 on delta, v) */
    double *escratch;  /* ne: e when the energy is read */
    double kinetic[2][2];  /* W' M W */
    double c_el[2], ca_spring[2], ca_dashpot[2];
    int dissipates;        /* an element dissipates: energy_dissipated = work - (stored - stored(0)), else 0 */
    double stored0;        /* energy_stored at t = 0 */
    GearWork account;      /* the work of the held torques */
} GearLinear;

/* ---- memory ---------------------------------------------------------------------------------- */
static int map_alloc(GearMap *mp, int ne, int N)
{
    mp->PT = (double *)malloc(sizeof(double) * (size_t)ne * N);
    mp->dPT = (double *)malloc(sizeof(double) * (size_t)ne * N);
    mp->key = 0.0;
    mp->used = 0;
    return (mp->PT && mp->dPT) ? 0 : -1;
}

static void map_free(GearMap *mp)
{
    free(mp->PT);
    free(mp->dPT);
    mp->PT = mp->dPT = NULL;
    mp->key = 0.0;
}

#define N_ARRAYS 7   /* aug, fcoef, s, work, stored_phi, heat_phi, escratch */
#define N_MODAL 7    /* lam, VinvB, OT, gu, cu, zbuf (z and znew), VRT */

/* the stepper with its caches and arrays (destroy of the interface) */
static void linear_free(GearStepper *s)
{
    GearLinear *g = (GearLinear *)s;
    double **const arrays[N_ARRAYS] = {&g->aug, &g->fcoef, &g->s, &g->work, &g->stored_phi, &g->heat_phi,
                                       &g->escratch};
    double **const modal[N_MODAL] = {&g->lam, &g->VinvB, &g->OT, &g->gu, &g->cu, &g->zbuf, &g->VRT};
    int i;
    for (i = 0; i < MAP_CACHE_SIZE; i++)
        map_free(&g->cache[i]);
    for (i = 0; i < GEAR_STEP_CACHE_SIZE; i++)
        map_free(&g->steps[i]);
    gear_free_arrays(N_ARRAYS, arrays);
    gear_free_arrays(N_MODAL, modal);
    free(g);
}

/* ---- propagators ----------------------------------------------------------------------------- */
/* P(key) and dP/dh(key), transposed, into the map; 0 or -1 (out of memory) */
static int compute_map(const GearLinear *g, double key, GearMap *mp)
{
    const int N = g->N, ne = g->ne;
    size_t nn = (size_t)N * N;
    double *A = (double *)malloc(sizeof(double) * nn * 2);
    double *E;
    int i, j, k;
    if (!A)
        return -1;
    E = A + nn;
    for (i = 0; i < (int)nn; i++)
        A[i] = g->aug[i] * key;
    if (gear_expm(N, A, E) != 0) {
        free(A);
        return -1;
    }
    for (i = 0; i < ne; i++)
        for (j = 0; j < N; j++)
            mp->PT[(size_t)j * ne + i] = E[(size_t)i * N + j];
    for (i = 0; i < ne; i++) {   /* dP = Aug[:ne] E */
        const double *a = g->aug + (size_t)i * N;
        for (j = 0; j < N; j++)
            A[j] = 0.0;
        for (k = 0; k < N; k++) {
            const double *erow = E + (size_t)k * N;
            if (a[k] == 0.0)
                continue;
            for (j = 0; j < N; j++)
                A[j] += a[k] * erow[j];
        }
        for (j = 0; j < N; j++)
            mp->dPT[(size_t)j * ne + i] = A[j];
    }
    mp->key = key;
    free(A);
    return 0;
}

/* the entry of key among the n slots (marked used), or NULL with *victim the slot to fill: an
 * empty one, else the least recently used */
static GearMap *lookup(GearLinear *g, GearMap *slots, int n, double key, GearMap **victim)
{
    int i;
    *victim = NULL;
    for (i = 0; i < n; i++) {
        GearMap *mp = &slots[i];
        if (mp->PT && mp->key == key) {
            mp->used = ++g->clock;
            return mp;
        }
    }
    for (i = 0; i < n; i++) {
        GearMap *mp = &slots[i];
        if (!mp->PT) {
            *victim = mp;
            break;
        }
        if (!*victim || mp->used < (*victim)->used)
            *victim = mp;
    }
    return NULL;
}

static GearMap *find_map(GearLinear *g, double key)
{
    GearMap *victim, *mp = lookup(g, g->cache, MAP_CACHE_SIZE, key, &victim);
    if (mp)
        return mp;
    if (!victim->PT && map_alloc(victim, g->ne, g->N) != 0) {
        map_free(victim);
        return NULL;
    }
    if (compute_map(g, key, victim) != 0) {
        victim->key = 0.0;
        victim->used = 0;
        return NULL;
    }
    victim->used = ++g->clock;
    return victim;
}

/* the propagator of the exact step size h (LRU per h; from the map of its 9-digit key) */
static GearMap *find_step(GearLinear *g, double h)
{
    const size_t n = (size_t)g->ne * g->N;
    GearMap *victim, *mp = lookup(g, g->steps, GEAR_STEP_CACHE_SIZE, h, &victim);
    double key;
    size_t k;
    if (mp)
        return mp;
    key = gear_step_key(h);
    mp = find_map(g, key);
    if (!mp)
        return NULL;
    if (!victim->PT && !(victim->PT = (double *)malloc(sizeof(double) * n)))
        return NULL;
    if (h == key) {
        memcpy(victim->PT, mp->PT, sizeof(double) * n);
    } else {   /* first-order correction to the step actually asked for: error ~(h - key)^2 */
        const double dh = h - key;
        for (k = 0; k < n; k++)
            victim->PT[k] = mp->PT[k] + dh * mp->dPT[k];
    }
    victim->key = h;
    victim->used = ++g->clock;
    return victim;
}

/* ---- the energy account ---------------------------------------------------------------------- */
/* the elastic state e (ne) now: s[:ne], or VR z in the modal form */
static void elastic_state(const GearLinear *g, double *e)
{
    int i;
    if (!g->modal) {
        memcpy(e, g->s, sizeof(double) * (size_t)g->ne);
        return;
    }
    for (i = 0; i < g->ne; i++)
        e[i] = 0.0;
    gear_axpy_matvec(g->simd, g->ne, g->ne, g->VRT, g->z, e);
}

/* energy_stored of (e, omega_r) and the heat flow of e: 1/2 m_r omega_r^2 + 1/2 v' W'MW v, per mesh
 * 1/2 c delta^2 + 1/2 ca spring (delta - delta0)^2 + 1/2 sum_j ca w_j phi_j^2; the heat flow per mesh
 * ca (dashpot v^2 + sum_j w_j z_j phi_j^2) */
static void stored_and_heat(const GearLinear *g, const GearCore *core, const double *e, double omega_r,
                            double *stored, double *heat)
{
    const double *v = e + 2;
    double E = 0.5 * core->m_r * omega_r * omega_r, q = 0.0, sp = 0.0, hp = 0.0;
    int i, k;
    E += 0.5 * (v[0] * (g->kinetic[0][0] * v[0] + g->kinetic[0][1] * v[1])
                + v[1] * (g->kinetic[1][0] * v[0] + g->kinetic[1][1] * v[1]));
    for (i = 0; i < 2; i++) {
        const double d = e[i] - g->delta0[i];
        E += 0.5 * g->c_el[i] * e[i] * e[i] + 0.5 * g->ca_spring[i] * d * d;
        q += g->ca_dashpot[i] * v[i] * v[i];
    }
    for (k = 4; k < g->ne; k++) {
        sp += g->stored_phi[k] * e[k] * e[k];
        hp += g->heat_phi[k] * e[k] * e[k];
    }
    *stored = E + 0.5 * sp;
    *heat = q + hp;
}

/* ---- stepping -------------------------------------------------------------------------------- */
/* the ten outputs from the state x = (e, tau, delta0) (N entries; the relaxed start is set by
 * gear_linear_new) */
static void outputs_of(const GearCore *g, const GearLinear *l, const double *x, double theta_r, double omega_r,
                       double *out)
{
    const int N = l->N;
    int i, k;
    for (i = 0; i < 3; i++) {   /* theta = u0 theta_r + W delta, omega = u0 omega_r + W v */
        out[i] = g->u0[i] * theta_r + (g->W[i][0] * x[0] + g->W[i][1] * x[1]);
        out[3 + i] = g->u0[i] * omega_r + (g->W[i][0] * x[2] + g->W[i][1] * x[3]);
    }
    out[6] = x[0];
    out[7] = x[1];
    for (i = 0; i < 2; i++) {
        const double *f = l->fcoef + (size_t)i * N;   /* zero on the tau entries */
        double F = 0.0;
        for (k = 0; k < N; k++)
            F += f[k] * x[k];
        out[8 + i] = F;
    }
}

static int expm_step(GearLinear *g, const GearCore *core, double h, const double tau[3], double f,
                     double outputs[GEAR_N_OUTPUTS])
{
    const int ne = g->ne, N = g->N;
    double *e_new = g->work, out[GEAR_N_OUTPUTS], theta_r, omega_r, *tmp, held[3];
    GearMap *sm = g->last;
    int i;
    if (!sm || sm->key != h) {   /* not the step size of the previous step */
        g->last = NULL;        /* find_step may reuse its slot */
        sm = find_step(g, h);
        if (!sm)
            return -1;
        g->last = sm;
    }
    memcpy(held, g->s + ne, sizeof held);   /* the torque slots, restored if the step is refused */
    g->s[ne] = tau[0];
    g->s[ne + 1] = tau[1];
    g->s[ne + 2] = tau[2];
    for (i = 0; i < ne; i++)
        e_new[i] = 0.0;
    gear_axpy_matvec(g->simd, ne, N, sm->PT, g->s, e_new);
    /* rigid mode in closed form with the exact h */
    theta_r = g->theta_r + h * g->omega_r + 0.5 * h * h * f;
    omega_r = g->omega_r + h * f;
    for (i = ne; i < N; i++)
        e_new[i] = g->s[i];
    outputs_of(core, g, e_new, theta_r, omega_r, out);
    for (i = 0; i < GEAR_N_OUTPUTS + ne; i++)
        if (!isfinite(i < GEAR_N_OUTPUTS ? out[i] : e_new[i - GEAR_N_OUTPUTS])) {
            memcpy(g->s + ne, held, sizeof held);
            return 1;
        }
    tmp = g->s;
    g->s = e_new;
    g->work = tmp;
    g->theta_r = theta_r;
    g->omega_r = omega_r;
    memcpy(outputs, out, sizeof out);
    return 0;
}

/* ---- the modal form -------------------------------------------------------------------------- */
/* (xr + i xi) / (yr + i yi) by Smith's method; the results may alias the arguments */
static void complex_divide(double xr, double xi, double yr, double yi, double *zr, double *zi)
{
    double r, d, re, im;
    if (fabs(yr) >= fabs(yi)) {
        r = yi / yr;
        d = yr + yi * r;
        re = (xr + xi * r) / d;
        im = (xi - xr * r) / d;
    } else {
        r = yr / yi;
        d = yi + yr * r;
        re = (xr * r + xi) / d;
        im = (xi * r - xr) / d;
    }
    *zr = re;
    *zi = im;
}

/* The modal form of the elastic generator A = Aug[:ne, :ne] (MemoryStepper._build_modes); 0 (g->modal
 * says whether it is used), -1 when out of memory. Needs Aug, fcoef and the initial s. */
static int build_modes(GearLinear *g, const GearCore *core)
{
    const int ne = g->ne, N = g->N;
    const size_t nn = (size_t)ne * ne;
    double *buf = (double *)malloc(sizeof(double) * (5 * nn + 4 * (size_t)ne));
    double *A, *Ab, *Vb, *Vbi, *W, *d, *wr, *wi;
    int *col = (int *)malloc(sizeof(int) * (size_t)ne);
    int i, j, k, rc, m;
    g->modal = 0;
    if (!buf || !col) {
        free(buf);
        free(col);
        return -1;
    }
    A = buf; Ab = A + nn; Vb = Ab + nn; Vbi = Vb + nn; W = Vbi + nn; d = W + nn; wr = d + ne; wi = wr + ne;
    for (i = 0; i < ne; i++)
        memcpy(A + (size_t)i * ne, g->aug + (size_t)i * N, sizeof(double) * (size_t)ne);
    rc = gear_balance_scaling(ne, A, d) != 0 ? 1 : 0;
    if (rc == 0) {
        memcpy(Ab, A, sizeof(double) * nn);
        rc = gear_eigen(ne, A, wr, wi, Vb);
    }
    if (rc == 0)
        rc = gear_inverse(ne, Vb, Vbi);
    /* two Newton steps on the decomposition: the QR iteration leaves errors of ~eps |Ab| in every
     * eigenvalue (the slow kernel modes' |lambda| is down to 1e-13 |Ab|) and eigenvector. Measured
     * against 30-digit eigenvalues of 48-state generators: relative errors up to 5e-4 after the QR
     * iteration (numpy's too), 1e-7 after one step, 1e-14 after two (of 144 states: 2e-8 in the
     * slowest, 3.6e-7 rad/s). The outputs of 200 steps of 10 us were off by up to 2e-12 of their peak
     * against a 34-digit reference of the same system without the steps, by 2.6e-14 with them. */
    for (i = 0; i < 2 && rc == 0; i++) {
        rc = gear_eigen_refine(ne, Ab, wr, wi, Vb, Vbi);
        if (rc == 0)
            rc = gear_inverse(ne, Vb, Vbi);
    }
    if (rc == 0) {
        g->condition = gear_eigenvector_condition(ne, wi, Vb, Vbi);
        for (i = 0; i < ne; i++)
            if (wr[i] == 0.0 && wi[i] == 0.0)
                rc = 1;
        if (!(g->condition <= GEAR_MODAL_CONDITION_LIMIT))
            rc = 1;
    }
    if (rc == 0) {
        double **const arrays[N_MODAL] = {&g->lam, &g->VinvB, &g->OT, &g->gu, &g->cu, &g->zbuf, &g->VRT};
        const size_t n[N_MODAL] = {(size_t)ne, (size_t)ne * 5, (size_t)ne * GEAR_N_OUTPUTS, (size_t)ne, (size_t)ne,
                                   2 * (size_t)ne, nn};
        rc = gear_alloc_arrays(N_MODAL, arrays, n) != 0 ? -1 : 0;
        g->z = g->zbuf;
        g->znew = g->zbuf ? g->zbuf + ne : NULL;
    }
    if (rc != 0) {
        free(buf);
        free(col);
        return rc < 0 ? -1 : 0;
    }
    /* the modal layout: the real eigenvalues first (in the order found), then the pairs; col[k] is
     * the column of Vb of layout entry k (a pair: its real part, the imaginary part next to it) */
    m = 0;
    for (j = 0; j < ne; j++)
        if (wi[j] == 0.0)
            col[m++] = j;
    g->nr = m;
    for (j = 0; j < ne; j++)
        if (wi[j] > 0.0) {
            col[m++] = j;
            col[m++] = j + 1;
        }
    /* V = D Vb, V^-1 = Vb^-1 D^-1; W: the rows of V^-1 in the modal layout, a pair's (w_j - i w_j+1) / 2
     * as (Re, Im) rows */
    for (i = 0; i < ne; i++)
        for (j = 0; j < ne; j++) {
            Vb[(size_t)i * ne + j] *= d[i];
            Vbi[(size_t)i * ne + j] /= d[j];
        }
    for (k = 0; k < ne; k++) {
        const int pair = k >= g->nr, re = pair && (k - g->nr) % 2 == 0;
        const double f = !pair ? 1.0 : re ? 0.5 : -0.5;
        const double *row = Vbi + (size_t)col[k] * ne;
        for (j = 0; j < ne; j++)
            W[(size_t)k * ne + j] = f * row[j];
        if (!pair) {
            g->lam[k] = wr[col[k]];
        } else if (re) {
            g->lam[k] = wr[col[k]];
            g->lam[k + 1] = wi[col[k]];
        }
    }
    /* V^-1 B (B: the tau and delta0 columns of Aug) and the initial modal state V^-1 e0 */
    for (k = 0; k < ne; k++) {
        const double *w = W + (size_t)k * ne;
        for (j = 0; j < 5; j++) {
            double acc = 0.0;
            for (i = 0; i < ne; i++)
                acc += w[i] * g->aug[(size_t)i * N + ne + j];
            g->VinvB[(size_t)k * 5 + j] = acc;
        }
        g->z[k] = gear_dot(ne, w, g->s);
    }
    for (k = 0; k < ne; k++) {   /* over lambda */
        double *b = g->VinvB + (size_t)k * 5;
        if (k < g->nr) {
            for (j = 0; j < 5; j++)
                b[j] /= g->lam[k];
        } else {
            double *bi = b + 5;
            for (j = 0; j < 5; j++)
                complex_divide(b[j], bi[j], g->lam[k], g->lam[k + 1], &b[j], &bi[j]);
            k++;
        }
    }
    /* the output map L V: theta = W delta, omega = W v, delta, F = fcoef e (elastic parts); a pair's
     * columns 2 Re(L v) and -2 Im(L v): Re((L v) z) + Re((L conj v) conj z) = 2 Re(L v) Re z - 2 Im(L v) Im z */
    for (k = 0; k < ne; k++) {
        const int pair = k >= g->nr, re = pair && (k - g->nr) % 2 == 0;
        const double f = !pair ? 1.0 : re ? 2.0 : -2.0;
        double v[4], *o = g->OT + (size_t)k * GEAR_N_OUTPUTS;
        const double (*Wm)[2] = core->W;
        for (i = 0; i < 4; i++)
            v[i] = Vb[(size_t)i * ne + col[k]];
        for (i = 0; i < 3; i++) {
            o[i] = f * (Wm[i][0] * v[0] + Wm[i][1] * v[1]);
            o[3 + i] = f * (Wm[i][0] * v[2] + Wm[i][1] * v[3]);
        }
        o[6] = f * v[0];
        o[7] = f * v[1];
        for (i = 0; i < 2; i++) {
            const double *fc = g->fcoef + (size_t)i * N;
            double acc = 0.0;
            for (j = 0; j < ne; j++)
                acc += fc[j] * Vb[(size_t)j * ne + col[k]];
            o[8 + i] = f * acc;
        }
        for (j = 0; j < ne; j++)   /* e = VR z (the energy account) */
            g->VRT[(size_t)k * ne + j] = f * Vb[(size_t)j * ne + col[k]];
    }
    g->modal = 1;
    free(buf);
    free(col);
    return 0;
}

/* (e^{lambda h}, expm1(lambda h)) per mode for the exact step size h (MemoryStepper._modal_factors),
 * from the LRU of step sizes; NULL when out of memory */
static GearMap *find_factors(GearLinear *g, double h)
{
    const int ne = g->ne, nr = g->nr;
    GearMap *victim, *mp = lookup(g, g->steps, GEAR_STEP_CACHE_SIZE, h, &victim);
    double *mu, *m1;
    int k;
    if (mp)
        return mp;
    if (!victim->PT && !(victim->PT = (double *)malloc(sizeof(double) * 2 * (size_t)ne)))
        return NULL;
    mu = victim->PT;
    m1 = mu + ne;
    for (k = 0; k < nr; k++) {
        m1[k] = expm1(g->lam[k] * h);
        mu[k] = m1[k] + 1.0;   /* within an ulp of exp */
    }
    for (k = nr; k < ne; k += 2) {   /* a pair a + ib */
        const double a1 = expm1(g->lam[k] * h), b = g->lam[k + 1];
        const double cb = cos(b * h), sb = sin(b * h), sh = sin(0.5 * b * h), ea = a1 + 1.0;
        mu[k] = ea * cb;
        mu[k + 1] = ea * sb;
        m1[k] = a1 * cb - 2.0 * sh * sh;
        m1[k + 1] = ea * sb;
    }
    victim->key = h;
    victim->used = ++g->clock;
    return victim;
}

static int modal_step(GearLinear *g, const GearCore *core, double h, const double tau[3], double f,
                      double outputs[GEAR_N_OUTPUTS])
{
    const int ne = g->ne, nr = g->nr;
    const double *mu, *z = g->z;
    double *zn = g->znew, out[GEAR_N_OUTPUTS], theta_r, omega_r;
    GearMap *fm = g->last;
    int i, k;
    if (!g->gu_valid || tau[0] != g->gu_tau[0] || tau[1] != g->gu_tau[1] || tau[2] != g->gu_tau[2]) {
        const double u[5] = {tau[0], tau[1], tau[2], g->delta0[0], g->delta0[1]};
        for (k = 0; k < ne; k++)
            g->gu[k] = gear_dot(5, g->VinvB + (size_t)k * 5, u);
        memcpy(g->gu_tau, tau, sizeof g->gu_tau);
        g->gu_valid = 1;
        g->cu_valid = 0;
    }
    if (!fm || fm->key != h) {   /* not the step size of the previous step */
        g->last = NULL;          /* find_factors may reuse its slot */
        fm = find_factors(g, h);
        if (!fm)
            return -1;
        g->last = fm;
        g->cu_valid = 0;
    }
    mu = fm->PT;
    if (!g->cu_valid) {   /* c = expm1(lambda h) gu, kept while h and the torques stay */
        const double *m1 = mu + ne, *gu = g->gu;
        for (k = 0; k < nr; k++)
            g->cu[k] = m1[k] * gu[k];
        for (k = nr; k < ne; k += 2) {
            g->cu[k] = m1[k] * gu[k] - m1[k + 1] * gu[k + 1];
            g->cu[k + 1] = m1[k] * gu[k + 1] + m1[k + 1] * gu[k];
        }
        g->cu_valid = 1;
    }
    for (k = 0; k < nr; k++)   /* z <- mu z + c */
        zn[k] = mu[k] * z[k] + g->cu[k];
    for (k = nr; k < ne; k += 2) {
        zn[k] = (mu[k] * z[k] - mu[k + 1] * z[k + 1]) + g->cu[k];
        zn[k + 1] = (mu[k] * z[k + 1] + mu[k + 1] * z[k]) + g->cu[k + 1];
    }
    theta_r = g->theta_r + h * g->omega_r + 0.5 * h * h * f;
    omega_r = g->omega_r + h * f;
    for (i = 0; i < GEAR_N_OUTPUTS; i++)
        out[i] = 0.0;
    gear_axpy_matvec(g->simd, GEAR_N_OUTPUTS, ne, g->OT, zn, out);
    for (i = 0; i < 3; i++) {
        out[i] += core->u0[i] * theta_r;
        out[3 + i] += core->u0[i] * omega_r;
    }
    out[8] += g->F0[0];
    out[9] += g->F0[1];
    for (i = 0; i < GEAR_N_OUTPUTS + ne; i++)
        if (!isfinite(i < GEAR_N_OUTPUTS ? out[i] : zn[i - GEAR_N_OUTPUTS]))
            return 1;
    g->znew = g->z;
    g->z = zn;
    g->theta_r = theta_r;
    g->omega_r = omega_r;
    memcpy(outputs, out, sizeof out);
    return 0;
}

static int linear_step(GearStepper *s, const GearCore *core, double h, const double tau[3], double f,
                       double outputs[GEAR_N_OUTPUTS])
{
    GearLinear *g = (GearLinear *)s;
    const int rc = g->modal ? modal_step(g, core, h, tau, f, outputs) : expm_step(g, core, h, tau, f, outputs);
    if (rc == 0)
        gear_work_step(&g->account, tau, outputs);
    return rc;
}

/* ---- the energy outputs ---------------------------------------------------------------------- */
static void linear_energy(const GearStepper *s, const GearCore *core, double out[GEAR_N_ENERGY_OUTPUTS])
{
    const GearLinear *g = (const GearLinear *)s;
    double stored, heat;
    elastic_state(g, g->escratch);   /* scratch (the stepper's heap memory, not its state) */
    stored_and_heat(g, core, g->escratch, g->omega_r, &stored, &heat);
    out[0] = g->dissipates ? heat : 0.0;
    out[1] = g->dissipates ? gear_work_done(&g->account, g->account.theta) - (stored - g->stored0) : 0.0;
    out[2] = stored;
}

/* ---- the mesh output and the FMU state ------------------------------------------------------- */
static double linear_flank(const GearStepper *s, int i, double F)
{
    (void)s;
    (void)i;
    return F >= 0.0 ? 1.0 : -1.0;   /* always closed: the sign of the force tells the flank */
}

/* the modal form: z (ne), theta_r, omega_r, delta0 (2); the expm path: s (N: e, tau, delta0),
 * theta_r, omega_r; then the energy account (ENERGY_STATE): energy_stored(0), the work of the runs
 * before the current one, whether there is a current run, its torques and its first angles, the angles now */
#define ENERGY_STATE (1 + GEAR_WORK_STATE)

static size_t linear_state_size(const GearStepper *s)
{
    const GearLinear *g = (const GearLinear *)s;
    return (g->modal ? (size_t)g->ne + 4 : (size_t)g->N + 2) + ENERGY_STATE;
}

static void save_energy(const GearLinear *g, double *out)
{
    out[0] = g->stored0;
    gear_work_save(&g->account, out + 1);
}

/* 0, or -1 when not a valid energy state (nothing changed) */
static int load_energy(GearLinear *g, const double *in)
{
    if (gear_work_load(&g->account, in + 1) != 0)
        return -1;
    g->stored0 = in[0];
    return 0;
}

static void linear_save(const GearStepper *s, double *out)
{
    const GearLinear *g = (const GearLinear *)s;
    if (g->modal) {
        memcpy(out, g->z, sizeof(double) * (size_t)g->ne);
        out += g->ne;
        out[2] = g->delta0[0];
        out[3] = g->delta0[1];
    } else {
        memcpy(out, g->s, sizeof(double) * (size_t)g->N);
        out += g->N;
    }
    out[0] = g->theta_r;
    out[1] = g->omega_r;
    save_energy(g, out + (g->modal ? 4 : 2));
}

/* the delta0 part of the forces */
static void set_delta0(GearLinear *g, const double delta0[2])
{
    int i;
    g->delta0[0] = delta0[0];
    g->delta0[1] = delta0[1];
    for (i = 0; i < 2; i++) {
        const double *f = g->fcoef + (size_t)i * g->N + g->ne + 3;
        g->F0[i] = f[0] * delta0[0] + f[1] * delta0[1];
    }
}

static int linear_load(GearStepper *s, const double *in)
{
    GearLinear *g = (GearLinear *)s;
    if (load_energy(g, in + (g->modal ? (size_t)g->ne + 4 : (size_t)g->N + 2)) != 0)
        return -1;
    if (g->modal) {
        memcpy(g->z, in, sizeof(double) * (size_t)g->ne);
        in += g->ne;
        set_delta0(g, in + 2);
        g->gu_valid = g->cu_valid = 0;   /* V^-1 B u (with delta0) is formed again at the next step */
    } else {
        memcpy(g->s, in, sizeof(double) * (size_t)g->N);
        in += g->N;
    }
    g->theta_r = in[0];
    g->omega_r = in[1];
    return 0;
}

/* ---- construction ---------------------------------------------------------------------------- */
static const GearStepperOps OPS = {linear_step, linear_flank, linear_energy, linear_state_size, linear_save,
                                   linear_load, linear_free};

GearStepper *gear_linear_new(const GearCore *core, const GearParameters *p, const GearKernel kern[2],
                             double outputs[GEAR_N_OUTPUTS])
{
    GearLinear *g = (GearLinear *)calloc(1, sizeof(GearLinear));
    const double *m = core->mass;
    double delta0[2], v0[2];
    GearInitial init;
    int i, j, k, ne, N, start;
    if (!g)
        return NULL;
    g->base.ops = &OPS;
    ne = core->ne;
    N = ne + 5;
    g->ne = ne;
    g->N = N;
    g->simd = core->simd;
    {
        double **const arrays[N_ARRAYS] = {&g->aug, &g->fcoef, &g->s, &g->work, &g->stored_phi, &g->heat_phi,
                                           &g->escratch};
        const size_t n[N_ARRAYS] = {(size_t)N * N, (size_t)2 * N, (size_t)N, (size_t)N, (size_t)ne, (size_t)ne,
                                    (size_t)ne};
        if (gear_alloc_arrays(N_ARRAYS, arrays, n) != 0) {
            linear_free(&g->base);
            return NULL;
        }
    }
    /* F_i = fcoef_i . s */
    start = 4;
    for (i = 0; i < 2; i++) {
        double *f = g->fcoef + (size_t)i * N;
        const double ca = p->c_alpha[i];
        f[i] = p->c[i] + ca * kern[i].spring;
        f[ne + 3 + i] = -ca * kern[i].spring;
        f[2 + i] = ca * kern[i].dashpot;
        for (j = 0; j < kern[i].n; j++) {
            f[start + j] = ca * kern[i].weights[j];
            g->aug[(size_t)(start + j) * N + start + j] = -kern[i].rates[j];
            g->aug[(size_t)(start + j) * N + 2 + i] = 1.0;
            g->stored_phi[start + j] = ca * kern[i].weights[j];
            g->heat_phi[start + j] = ca * kern[i].weights[j] * kern[i].rates[j];
        }
        g->c_el[i] = p->c[i];
        g->ca_spring[i] = ca * kern[i].spring;
        g->ca_dashpot[i] = ca * kern[i].dashpot;
        g->dissipates |= gear_kernel_dissipates(&kern[i], ca);
        start += kern[i].n;
    }
    for (i = 0; i < 2; i++)   /* W' M W */
        for (j = 0; j < 2; j++)
            g->kinetic[i][j] = core->W[0][i] * m[0] * core->W[0][j] + core->W[1][i] * m[1] * core->W[1][j]
                               + core->W[2][i] * m[2] * core->W[2][j];
    for (i = 0; i < 2; i++) {
        double *row = g->aug + (size_t)(2 + i) * N;
        g->aug[(size_t)i * N + 2 + i] = 1.0;          /* delta' = v */
        for (k = 0; k < N; k++)                        /* v' = G' M^-1 tau - Q F */
            row[k] = -(core->Q[i][0] * g->fcoef[k] + core->Q[i][1] * g->fcoef[(size_t)N + k]);
    }
    {   /* G' M^-1 (2 x 3) on the tau columns */
        const double *r = core->r;
        const double GtMi[2][3] = {{r[0] / m[0], -r[1] / m[1], 0.0}, {0.0, r[2] / m[1], -r[3] / m[2]}};
        for (i = 0; i < 2; i++)
            for (k = 0; k < 3; k++)
                g->aug[(size_t)(2 + i) * N + ne + k] += GtMi[i][k];
    }
    /* initial state */
    gear_initial(p, &init);
    delta0[0] = init.delta0[0];
    delta0[1] = init.delta0[1];
    v0[0] = init.v0[0];
    v0[1] = init.v0[1];
    g->s[0] = delta0[0];
    g->s[1] = delta0[1];
    g->s[2] = v0[0];
    g->s[3] = v0[1];
    g->s[ne + 3] = delta0[0];
    g->s[ne + 4] = delta0[1];
    set_delta0(g, delta0);
    g->omega_r = (m[0] * core->u0[0] * p->omega0[0] + m[1] * core->u0[1] * p->omega0[1]
                  + m[2] * core->u0[2] * p->omega0[2]) / core->m_r;
    g->theta_r = p->theta0[0] - (core->W[0][0] * delta0[0] + core->W[0][1] * delta0[1]);
    /* t = 0: the initial values themselves; the element is relaxed, F = c delta0 (not even the
     * dashpot part has built up) */
    outputs[0] = p->theta0[0];
    outputs[1] = (core->r[0] * p->theta0[0] - delta0[0]) / core->r[1];
    outputs[2] = (core->r[2] * outputs[1] - delta0[1]) / core->r[3];
    for (i = 0; i < 3; i++)
        outputs[3 + i] = p->omega0[i];
    outputs[6] = delta0[0];
    outputs[7] = delta0[1];
    outputs[8] = p->c[0] * delta0[0];
    outputs[9] = p->c[1] * delta0[1];
    {   /* the energy account from the initial state */
        double heat;
        stored_and_heat(g, core, g->s, g->omega_r, &g->stored0, &heat);
        memcpy(g->account.theta, outputs, sizeof g->account.theta);
    }
    if (build_modes(g, core) != 0) {
        linear_free(&g->base);
        return NULL;
    }
    return &g->base;
}

