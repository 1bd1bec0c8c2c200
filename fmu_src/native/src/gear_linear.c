/* The memory solver of the linear mesh, as fracgear.solvers.memory.MemoryStepper: the augmented
 * system of the elastic state and its exact step (see gear_linear.h). Uses gear_linalg.c and
 * gear_core.c (geometry, kernels, rigid acceleration, initial state).
 *
 * The elastic state e = (delta (2), v = delta' (2), phi_1 (n1), phi_2 (n2)) obeys
 *   delta' = v,  v' = G' M^-1 (tau - G F),  phi_ij' = -z_ij phi_ij + v_i,
 *   F_i = c_i delta_i + ca_i [spring_i (delta_i - delta0_i) + dashpot_i v_i + sum_j w_ij phi_ij].
 * With tau held over a step, s = (e, tau, delta0) advances exactly: e_new = P(h) s with
 * P(h) = expm(Aug h)[:ne]. Propagator reuse: key = h rounded to 9 significant digits, one expm per
 * key, and the step uses P(key) + (h - key) dP/dh(key) with dP/dh = Aug[:ne] expm(Aug key) (P(key)
 * itself when h == key), formed once per exact h, so a step is one matrix-vector product, results
 * are continuous in h and a replay is bit-identical (the propagator depends on h alone). The rigid
 * mode advances in closed form with the exact h.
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
    int N;             /* augmented dimension ne + 5: (e, tau (3), delta0 (2)) */
    double *aug;       /* N x N row-major */
    double *fcoef;     /* 2 x N: F_i = fcoef_i . s */
    GearMap cache[MAP_CACHE_SIZE];
    GearMap steps[GEAR_STEP_CACHE_SIZE];
    GearMap *last;     /* the propagator of the previous step (no lookup while h repeats) */
    unsigned long clock;
    double *work;      /* N: scratch for the next state */
    /* the dynamic state */
    double *s;         /* N: (e, tau, delta0) */
    double theta_r, omega_r;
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

#define N_ARRAYS 4   /* aug, fcoef, s, work */

/* the stepper with its caches and arrays (destroy of the interface) */
static void linear_free(GearStepper *s)
{
    GearLinear *g = (GearLinear *)s;
    double **const arrays[N_ARRAYS] = {&g->aug, &g->fcoef, &g->s, &g->work};
    int i;
    for (i = 0; i < MAP_CACHE_SIZE; i++)
        map_free(&g->cache[i]);
    for (i = 0; i < GEAR_STEP_CACHE_SIZE; i++)
        map_free(&g->steps[i]);
    gear_free_arrays(N_ARRAYS, arrays);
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

static int linear_step(GearStepper *s, const GearCore *core, double h, const double tau[3], double f,
                       double outputs[GEAR_N_OUTPUTS])
{
    GearLinear *g = (GearLinear *)s;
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
    gear_axpy_matvec(ne, N, sm->PT, g->s, e_new);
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

/* ---- the mesh output and the FMU state ------------------------------------------------------- */
static double linear_flank(const GearStepper *s, int i, double F)
{
    (void)s;
    (void)i;
    return F >= 0.0 ? 1.0 : -1.0;   /* always closed: the sign of the force tells the flank */
}

/* s (N: e, tau, delta0), theta_r, omega_r */
static size_t linear_state_size(const GearStepper *s)
{
    return (size_t)((const GearLinear *)s)->N + 2;
}

static void linear_save(const GearStepper *s, double *out)
{
    const GearLinear *g = (const GearLinear *)s;
    memcpy(out, g->s, sizeof(double) * (size_t)g->N);
    out[g->N] = g->theta_r;
    out[g->N + 1] = g->omega_r;
}

static int linear_load(GearStepper *s, const double *in)
{
    GearLinear *g = (GearLinear *)s;
    memcpy(g->s, in, sizeof(double) * (size_t)g->N);
    g->theta_r = in[g->N];
    g->omega_r = in[g->N + 1];
    return 0;
}

/* ---- construction ---------------------------------------------------------------------------- */
static const GearStepperOps OPS = {linear_step, linear_flank, linear_state_size, linear_save, linear_load,
                                   linear_free};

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
    {
        double **const arrays[N_ARRAYS] = {&g->aug, &g->fcoef, &g->s, &g->work};
        const size_t n[N_ARRAYS] = {(size_t)N * N, (size_t)2 * N, (size_t)N, (size_t)N};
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
        }
        start += kern[i].n;
    }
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
    return &g->base;
}

