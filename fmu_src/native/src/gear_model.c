/* The gear train and its memory solver: elastic/rigid split, augmented system, exact step.
 *
 * G (3 x 2) = mesh vectors (delta = G' theta), M = diag(J_1, J_2 + J_3, J_4). The rigid mode
 * u0 = (1, r1/r2, r1 r3/(r2 r4)) (G' u0 = 0) is advanced in closed form; the elastic state
 * e = (delta (2), v = delta' (2), phi_1 (n1), phi_2 (n2)) obeys
 *   delta' = v,  v' = G' M^-1 (tau - G F),  phi_ij' = -z_ij phi_ij + v_i,
 *   F_i = c_i delta_i + ca_i [spring_i (delta_i - delta0_i) + dashpot_i v_i + sum_j w_ij phi_ij].
 * With tau held over a step, s = (e, tau, delta0) advances exactly: e_new = P(h) s with
 * P(h) = expm(Aug h)[:ne]. Propagator reuse: key = h rounded to 9 significant digits, one expm per
 * key, and the step uses P(key) + (h - key) dP/dh(key) with dP/dh = Aug[:ne] expm(Aug key) (P(key)
 * itself when h == key), formed once per exact h, so a step is one matrix-vector product, results
 * are continuous in h and a replay is bit-identical (the propagator depends on h alone).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gear_model.h"

double gear_step_key(double h)
{
    char text[40];
    snprintf(text, sizeof text, "%.9g", h);
    return strtod(text, NULL);
}

#define SPLIT 134217729.0   /* 2^27 + 1: Veltkamp's constant, splits a double into two 26-bit halves */

/* a b = *p + *e exactly (Dekker's product with Veltkamp's split; |a b| far below overflow) */
static void two_product(double a, double b, double *p, double *e)
{
    double c, ah, bh;
    *p = a * b;
    c = SPLIT * a;
    ah = c - (c - a);
    c = SPLIT * b;
    bh = c - (c - b);
    *e = ((ah * bh - *p) + ah * (b - bh) + (a - ah) * bh) + (a - ah) * (b - bh);
}

/* n / d as a double-double hi + lo, (n_hi + n_lo) / (d_hi + d_lo) to ~2^-100 relative */
static void dd_divide(double n_hi, double n_lo, double d_hi, double d_lo, double *hi, double *lo)
{
    double q = n_hi / d_hi, p, e, rem, corr, s;
    two_product(q, d_hi, &p, &e);
    rem = ((n_hi - p) - e + n_lo) - q * d_lo;   /* n - q d; n_hi - p is exact (Sterbenz) */
    corr = rem / (d_hi + d_lo);
    s = q + corr;
    *lo = corr - (s - q);
    *hi = s;
}

/* u0' tau / m_r (rad/s^2) with u0' tau to about one rounding of its exact value: balanced torques
 * cancel, and a plain dot product would leave ~1e-16 |tau|, a spurious rigid acceleration whose
 * angle grows like t^2. u0[1], u0[2] as double-doubles of the exact ratios of the base radii, the
 * products error-free, the seven terms summed with Neumaier's compensation. */
static double rigid_acceleration(const GearSystem *g, const double tau[3])
{
    double terms[7], s = 0.0, c = 0.0;
    int i;
    if (fabs(tau[1]) >= 1e300 || fabs(tau[2]) >= 1e300)   /* the split would overflow */
        return (tau[0] + g->u0_hi[0] * tau[1] + g->u0_hi[1] * tau[2]) / g->m_r;
    terms[0] = tau[0];
    terms[1] = g->u0_lo[0] * tau[1];
    terms[2] = g->u0_lo[1] * tau[2];
    two_product(g->u0_hi[0], tau[1], &terms[3], &terms[4]);
    two_product(g->u0_hi[1], tau[2], &terms[5], &terms[6]);
    for (i = 0; i < 7; i++) {
        const double x = terms[i], t = s + x;
        c += fabs(s) >= fabs(x) ? (s - t) + x : (x - t) + s;
        s = t;
    }
    return (s + c) / g->m_r;
}

static void base_radii(const GearParameters *p, double r[4])
{
    const double c = cos(p->pressure_angle);
    r[0] = p->m_12 * p->z[0] * c / 2;
    r[1] = p->m_12 * p->z[1] * c / 2;
    r[2] = p->m_34 * p->z[2] * c / 2;
    r[3] = p->m_34 * p->z[3] * c / 2;
}

static void mass_diagonal(const GearParameters *p, double m[3])
{
    m[0] = p->J[0];
    m[1] = p->J[1] + p->J[2];
    m[2] = p->J[3];
}

/* G' M^-1 G (2 x 2, symmetric) */
static void coupling(const double r[4], const double m[3], double Q[2][2])
{
    Q[0][0] = r[0] * r[0] / m[0] + r[1] * r[1] / m[1];
    Q[0][1] = Q[1][0] = -r[1] * r[2] / m[1];
    Q[1][1] = r[2] * r[2] / m[1] + r[3] * r[3] / m[2];
}

void gear_frequencies(const GearParameters *p, double w[2])
{
    /* the elastic eigenvalues of M^-1 K are those of C^1/2 (G' M^-1 G) C^1/2 (2 x 2, symmetric) */
    double r[4], m[3], Q[2][2], a, b, d, mean, half, root;
    base_radii(p, r);
    mass_diagonal(p, m);
    coupling(r, m, Q);
    a = p->c[0] * Q[0][0];
    d = p->c[1] * Q[1][1];
    b = sqrt(p->c[0] * p->c[1]) * Q[0][1];
    mean = 0.5 * (a + d);
    half = 0.5 * (a - d);
    root = sqrt(half * half + b * b);
    w[0] = sqrt(mean - root);
    w[1] = sqrt(mean + root);
}

/* rigid mode u0 = (1, 1/i_12, 1/(i_12 i_34)) and its mass u0' M u0 */
static double rigid_mode(const double r[4], const double m[3], double u0[3])
{
    u0[0] = 1.0;
    u0[1] = 1.0 / (r[1] / r[0]);
    u0[2] = 1.0 / ((r[1] / r[0]) * (r[3] / r[2]));
    return m[0] * u0[0] * u0[0] + m[1] * u0[1] * u0[1] + m[2] * u0[2] * u0[2];
}

/* the relaxed static mesh forces of torques tau: G F = tau - a M u0 with a = u0' tau / m_r,
 * F = (G'G)^-1 G' (...) */
static void static_forces(const double r[4], const double m[3], const double u0[3], double m_r, const double tau[3],
                          double F[2])
{
    const double G[3][2] = {{r[0], 0.0}, {-r[1], r[2]}, {0.0, -r[3]}};
    const double acc = (u0[0] * tau[0] + u0[1] * tau[1] + u0[2] * tau[2]) / m_r;
    double rhs[3], GtG[2][2] = {{0, 0}, {0, 0}}, Gtr[2] = {0, 0}, dd;
    int i, j, k;
    for (k = 0; k < 3; k++)
        rhs[k] = tau[k] - acc * m[k] * u0[k];
    for (i = 0; i < 2; i++) {
        for (k = 0; k < 3; k++)
            Gtr[i] += G[k][i] * rhs[k];
        for (j = 0; j < 2; j++)
            for (k = 0; k < 3; k++)
                GtG[i][j] += G[k][i] * G[k][j];
    }
    dd = GtG[0][0] * GtG[1][1] - GtG[0][1] * GtG[1][0];
    F[0] = (GtG[1][1] * Gtr[0] - GtG[0][1] * Gtr[1]) / dd;
    F[1] = (GtG[0][0] * Gtr[1] - GtG[1][0] * Gtr[0]) / dd;
}

/* delta0 of the quasi-static state of the static forces F with a nonlinear mesh
 * (ContactStepper._quasi_static): F through the flank it loads, at the stiffness level and the
 * transmission error of the initial roll positions (from the angles of the geometric deflections) */
static void quasi_static_contact(const GearParameters *p, GearInitial *x, const double F[2])
{
    GearExcitation ex[2];
    double theta[3];
    int i;
    gear_excitations(p, ex);
    theta[0] = p->theta0[0];
    theta[1] = (x->r[0] * theta[0] - x->delta_geometric[0]) / x->r[1];
    theta[2] = (x->r[2] * theta[1] - x->delta_geometric[1]) / x->r[3];
    for (i = 0; i < 2; i++) {
        const double xi = gear_position(&ex[i], theta[ex[i].shaft]);
        const double c = p->c[i] * ex[i].factors[gear_level(&ex[i], xi)];
        x->delta0[i] += F[i] / c + copysign(p->backlash[i] / 2, F[i]) * (double)(F[i] != 0.0) + gear_error(&ex[i], xi);
    }
}

void gear_initial(const GearParameters *p, GearInitial *x)
{
    double m[3], u0[3], m_r;
    base_radii(p, x->r);
    mass_diagonal(p, m);
    m_r = rigid_mode(x->r, m, u0);
    /* G' theta0 and G' omega0, every product rounded on its own */
    x->delta_geometric[0] = x->r[0] * p->theta0[0] - x->r[1] * p->theta0[1];
    x->delta_geometric[1] = x->r[2] * p->theta0[1] - x->r[3] * p->theta0[2];
    x->v0[0] = x->r[0] * p->omega0[0] - x->r[1] * p->omega0[1];
    x->v0[1] = x->r[2] * p->omega0[1] - x->r[3] * p->omega0[2];
    x->delta0[0] = x->delta_geometric[0];
    x->delta0[1] = x->delta_geometric[1];
    if (p->quasi_static) {
        double F[2];
        static_forces(x->r, m, u0, m_r, p->tau0, F);
        if (gear_mesh_is_linear(p)) {
            x->delta0[0] += F[0] / p->c[0];
            x->delta0[1] += F[1] / p->c[1];
        } else {
            quasi_static_contact(p, x, F);
        }
    }
}

void gear_structure(const GearParameters *p, double key[GEAR_N_STRUCT])
{
    int i;
    key[0] = p->J[0]; key[1] = p->J[1]; key[2] = p->J[2]; key[3] = p->J[3];
    key[4] = p->z[0]; key[5] = p->z[1]; key[6] = p->z[2]; key[7] = p->z[3];
    key[8] = p->m_12; key[9] = p->m_34; key[10] = p->pressure_angle;
    key[11] = p->c[0]; key[12] = p->c[1];
    key[13] = p->alpha[0]; key[14] = p->alpha[1];
    key[15] = p->c_alpha[0]; key[16] = p->c_alpha[1];
    key[17] = p->tolerance;
    for (i = 0; i < 2; i++) {
        key[18 + 7 * i] = p->contact_ratio[i];
        key[19 + 7 * i] = p->stiffness_ratio[i];
        key[20 + 7 * i] = p->mesh_phase[i];
        key[21 + 7 * i] = p->backlash[i];
        key[22 + 7 * i] = p->ste[i][0];
        key[23 + 7 * i] = p->ste[i][1];
        key[24 + 7 * i] = p->ste[i][2];
    }
    key[32] = p->event_tolerance;
    key[33] = p->steps_per_mesh_cycle;
}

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

void gear_system_free(GearSystem *g)
{
    int i;
    if (!g)
        return;
    for (i = 0; i < GEAR_CACHE_SIZE; i++)
        map_free(&g->cache[i]);
    for (i = 0; i < GEAR_STEP_CACHE_SIZE; i++)
        free(g->steps[i].PT);
    gear_contact_free(g->contact);
    free(g->aug);
    free(g->fcoef);
    free(g->s);
    free(g->work);
    free(g);
}

/* the ten outputs from the state x = (e, tau, delta0) (N entries; the relaxed start is set by the
 * constructor) */
static void outputs_of(const GearSystem *g, const double *x, double theta_r, double omega_r, double *out)
{
    const int N = g->N;
    int i, k;
    for (i = 0; i < 3; i++) {   /* theta = u0 theta_r + W delta, omega = u0 omega_r + W v */
        out[i] = g->u0[i] * theta_r + (g->W[i][0] * x[0] + g->W[i][1] * x[1]);
        out[3 + i] = g->u0[i] * omega_r + (g->W[i][0] * x[2] + g->W[i][1] * x[3]);
    }
    out[6] = x[0];
    out[7] = x[1];
    for (i = 0; i < 2; i++) {
        const double *f = g->fcoef + (size_t)i * N;   /* zero on the tau entries */
        double F = 0.0;
        for (k = 0; k < N; k++)
            F += f[k] * x[k];
        out[8 + i] = F;
    }
}

/* S = pinv(G) (I - M u0 u0' / m_r) (fracgear.model.mesh.static_force_map), pinv(G) = (G'G)^-1 G' */
static void static_map(GearSystem *g)
{
    const double *r = g->r;
    const double G[3][2] = {{r[0], 0.0}, {-r[1], r[2]}, {0.0, -r[3]}};
    double GtG[2][2] = {{0, 0}, {0, 0}}, inv[2][2], pinv[2][3], share[3][3], det;
    int i, j, k;
    for (i = 0; i < 2; i++)
        for (j = 0; j < 2; j++)
            for (k = 0; k < 3; k++)
                GtG[i][j] += G[k][i] * G[k][j];
    det = GtG[0][0] * GtG[1][1] - GtG[0][1] * GtG[1][0];
    inv[0][0] = GtG[1][1] / det; inv[1][1] = GtG[0][0] / det;
    inv[0][1] = -GtG[0][1] / det; inv[1][0] = -GtG[1][0] / det;
    for (i = 0; i < 2; i++)
        for (k = 0; k < 3; k++)
            pinv[i][k] = inv[i][0] * G[k][0] + inv[i][1] * G[k][1];
    for (k = 0; k < 3; k++)
        for (j = 0; j < 3; j++)
            share[k][j] = (k == j ? 1.0 : 0.0) - g->mass[k] * g->u0[k] * g->u0[j] / g->m_r;
    for (i = 0; i < 2; i++)
        for (j = 0; j < 3; j++)
            g->static_map[i][j] = pinv[i][0] * share[0][j] + pinv[i][1] * share[1][j] + pinv[i][2] * share[2][j];
}

GearSystem *gear_system_new(const GearParameters *p)
{
    GearSystem *g = (GearSystem *)calloc(1, sizeof(GearSystem));
    GearKernel kern[2] = {{0, 0, 0, NULL, NULL}, {0, 0, 0, NULL, NULL}};
    double m[3], Q[2][2], Qi[2][2], det, fastest, w[2], delta0[2], v0[2];
    GearInitial init;
    int i, j, k, ne, N, start;
    if (!g)
        return NULL;
    gear_structure(p, g->structure);
    base_radii(p, g->r);
    mass_diagonal(p, m);
    coupling(g->r, m, Q);
    det = Q[0][0] * Q[1][1] - Q[0][1] * Q[1][0];
    Qi[0][0] = Q[1][1] / det; Qi[1][1] = Q[0][0] / det;
    Qi[0][1] = -Q[0][1] / det; Qi[1][0] = -Q[1][0] / det;
    {   /* W = M^-1 G Q^-1 */
        const double G[3][2] = {{g->r[0], 0.0}, {-g->r[1], g->r[2]}, {0.0, -g->r[3]}};
        for (i = 0; i < 3; i++)
            for (j = 0; j < 2; j++)
                g->W[i][j] = (G[i][0] * Qi[0][j] + G[i][1] * Qi[1][j]) / m[i];
    }
    g->m_r = rigid_mode(g->r, m, g->u0);
    {   /* r1/r2 and r1 r3/(r2 r4) of the base radii as double-doubles (rigid_acceleration) */
        double nh, nl, dh, dl;
        dd_divide(g->r[0], 0.0, g->r[1], 0.0, &g->u0_hi[0], &g->u0_lo[0]);
        two_product(g->r[0], g->r[2], &nh, &nl);
        two_product(g->r[1], g->r[3], &dh, &dl);
        dd_divide(nh, nl, dh, dl, &g->u0_hi[1], &g->u0_lo[1]);
    }
    memcpy(g->mass, m, sizeof g->mass);
    g->teeth[0] = p->z[0];
    g->teeth[1] = p->z[2];
    static_map(g);
    gear_frequencies(p, w);
    fastest = w[1] > GEAR_FASTEST_FLOOR ? w[1] : GEAR_FASTEST_FLOOR;
    for (i = 0; i < 2; i++)
        if (gear_kernel_build(&kern[i], p->alpha[i], p->tolerance, fastest, GEAR_HORIZON) != 0)
            goto fail;
    if (!gear_mesh_is_linear(p)) {
        if (gear_contact_new(g, p, kern) != 0)
            goto fail;
        gear_kernel_free(&kern[0]);
        gear_kernel_free(&kern[1]);
        return g;
    }
    ne = 4 + kern[0].n + kern[1].n;
    N = ne + 5;
    g->ne = ne;
    g->N = N;
    g->aug = (double *)calloc((size_t)N * N, sizeof(double));
    g->fcoef = (double *)calloc((size_t)2 * N, sizeof(double));
    g->s = (double *)calloc((size_t)N, sizeof(double));
    g->work = (double *)calloc((size_t)N, sizeof(double));
    if (!g->aug || !g->fcoef || !g->s || !g->work)
        goto fail;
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
        }
        start += kern[i].n;
    }
    for (i = 0; i < 2; i++) {
        double *row = g->aug + (size_t)(2 + i) * N;
        g->aug[(size_t)i * N + 2 + i] = 1.0;          /* delta' = v */
        for (k = 0; k < N; k++)                        /* v' = G' M^-1 tau - Q F */
            row[k] = -(Q[i][0] * g->fcoef[k] + Q[i][1] * g->fcoef[(size_t)N + k]);
    }
    {   /* G' M^-1 (2 x 3) on the tau columns */
        const double GtMi[2][3] = {{g->r[0] / m[0], -g->r[1] / m[1], 0.0}, {0.0, g->r[2] / m[1], -g->r[3] / m[2]}};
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
    g->omega_r = (m[0] * g->u0[0] * p->omega0[0] + m[1] * g->u0[1] * p->omega0[1]
                  + m[2] * g->u0[2] * p->omega0[2]) / g->m_r;
    g->theta_r = p->theta0[0] - (g->W[0][0] * delta0[0] + g->W[0][1] * delta0[1]);
    /* t = 0: the initial values themselves; the element is relaxed, F = c delta0 (not even the
     * dashpot part has built up) */
    g->outputs[0] = p->theta0[0];
    g->outputs[1] = (g->r[0] * p->theta0[0] - delta0[0]) / g->r[1];
    g->outputs[2] = (g->r[2] * g->outputs[1] - delta0[1]) / g->r[3];
    for (i = 0; i < 3; i++)
        g->outputs[3 + i] = p->omega0[i];
    g->outputs[6] = delta0[0];
    g->outputs[7] = delta0[1];
    g->outputs[8] = p->c[0] * delta0[0];
    g->outputs[9] = p->c[1] * delta0[1];
    gear_kernel_free(&kern[0]);
    gear_kernel_free(&kern[1]);
    return g;
fail:
    gear_kernel_free(&kern[0]);
    gear_kernel_free(&kern[1]);
    gear_system_free(g);
    return NULL;
}

/* P(key) and dP/dh(key), transposed, into the map; 0 or -1 (out of memory) */
static int compute_map(const GearSystem *g, double key, GearMap *mp)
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

static GearMap *find_map(GearSystem *g, double key)
{
    GearMap *victim = NULL;
    int i;
    for (i = 0; i < GEAR_CACHE_SIZE; i++) {
        GearMap *mp = &g->cache[i];
        if (mp->PT && mp->key == key) {
            mp->used = ++g->clock;
            return mp;
        }
    }
    for (i = 0; i < GEAR_CACHE_SIZE; i++) {   /* an empty slot, else the least recently used */
        GearMap *mp = &g->cache[i];
        if (!mp->PT) {
            victim = mp;
            break;
        }
        if (!victim || mp->used < victim->used)
            victim = mp;
    }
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
static GearStepMap *find_step(GearSystem *g, double h)
{
    const size_t n = (size_t)g->ne * g->N;
    GearStepMap *victim = NULL;
    GearMap *mp;
    double key;
    size_t k;
    int i;
    for (i = 0; i < GEAR_STEP_CACHE_SIZE; i++) {
        GearStepMap *sm = &g->steps[i];
        if (sm->PT && sm->h == h) {
            sm->used = ++g->clock;
            return sm;
        }
    }
    for (i = 0; i < GEAR_STEP_CACHE_SIZE; i++) {
        GearStepMap *sm = &g->steps[i];
        if (!sm->PT) {
            victim = sm;
            break;
        }
        if (!victim || sm->used < victim->used)
            victim = sm;
    }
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
    victim->h = h;
    victim->used = ++g->clock;
    return victim;
}

/* y += sum_j x[j] AT[j] (AT: cols x rows row-major): contiguous axpy updates, four columns per
 * pass (y is loaded and stored once per four columns), vectorised by the compiler (restrict, unit
 * stride); the summation order of every element is fixed and nothing is contracted into FMA, so
 * any vector width gives the same result. On x86-64 Linux (ifunc) GCC also builds an AVX2 clone
 * chosen at load time: the binary stays portable (no -march), AVX2 machines get 4-wide vectors. */
#if defined(__GNUC__) && defined(__x86_64__) && defined(__linux__) && !defined(GEAR_NO_CLONES)
__attribute__((target_clones("avx2", "default")))
#endif
static void axpy_matvec(int rows, int cols, const double *restrict AT, const double *restrict x,
                        double *restrict y)
{
    int i, j = 0;
    for (; j + 4 <= cols; j += 4) {
        const double x0 = x[j], x1 = x[j + 1], x2 = x[j + 2], x3 = x[j + 3];
        const double *restrict a0 = AT + (size_t)j * rows;
        const double *restrict a1 = a0 + rows;
        const double *restrict a2 = a1 + rows;
        const double *restrict a3 = a2 + rows;
        for (i = 0; i < rows; i++)
            y[i] = y[i] + a0[i] * x0 + a1[i] * x1 + a2[i] * x2 + a3[i] * x3;
    }
    for (; j < cols; j++) {
        const double xj = x[j];
        const double *restrict a = AT + (size_t)j * rows;
        for (i = 0; i < rows; i++)
            y[i] += a[i] * xj;
    }
}

/* the contact stepper's entry (a plain function: an exported ifunc would escape -fvisibility=hidden) */
void gear_axpy_matvec(int rows, int cols, const double *restrict AT, const double *restrict x,
                      double *restrict y)
{
    axpy_matvec(rows, cols, AT, x, y);
}

/* the rigid acceleration of tau, recomputed when tau changes */
static double rigid_acceleration_of(GearSystem *g, const double tau[3])
{
    if (!g->f_valid || tau[0] != g->f_tau[0] || tau[1] != g->f_tau[1] || tau[2] != g->f_tau[2]) {
        g->f = rigid_acceleration(g, tau);
        memcpy(g->f_tau, tau, sizeof g->f_tau);
        g->f_valid = 1;
    }
    return g->f;
}

static int linear_step(GearSystem *g, double h, const double tau[3])
{
    const int ne = g->ne, N = g->N;
    double *e_new = g->work, out[GEAR_N_OUTPUTS], theta_r, omega_r, *tmp, held[3];
    GearStepMap *sm = g->last;
    int i;
    if (!sm || sm->h != h) {   /* not the step size of the previous step */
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
    axpy_matvec(ne, N, sm->PT, g->s, e_new);
    /* rigid mode in closed form with the exact h */
    rigid_acceleration_of(g, tau);
    theta_r = g->theta_r + h * g->omega_r + 0.5 * h * h * g->f;
    omega_r = g->omega_r + h * g->f;
    for (i = ne; i < N; i++)
        e_new[i] = g->s[i];
    outputs_of(g, e_new, theta_r, omega_r, out);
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
    memcpy(g->outputs, out, sizeof out);
    return 0;
}

int gear_system_step(GearSystem *g, double h, const double tau[3])
{
    const int rc = g->contact ? gear_contact_step(g, h, tau, rigid_acceleration_of(g, tau)) : linear_step(g, h, tau);
    if (rc == 0) {
        g->stepped = 1;
        memcpy(g->torque, tau, sizeof g->torque);
    }
    return rc;
}
