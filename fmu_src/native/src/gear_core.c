/* The shared core of both memory steppers, as fracgear.solvers.memory.MemoryCore (used by
 * gear_linear.c and gear_contact.c alike): the train's geometry, masses and rigid mode, the
 * elastic/rigid split W, the kernels built for it, the rigid acceleration (cached per torque) and the
 * initial state (Stepper's, with the quasi-static start); the 9-digit key of the propagator caches;
 * the allocation of the steppers' arrays. Uses gear_kernel.c and gear_mesh.c.
 *
 * G (3 x 2) = mesh vectors (delta = G' theta), M = diag(J_1, J_2 + J_3, J_4). The rigid mode
 * u0 = (1, r1/r2, r1 r3/(r2 r4)) (G' u0 = 0) is advanced in closed form by the steppers; the
 * elastic motion is theta = u0 theta_r + W delta with W = M^-1 G (G' M^-1 G)^-1.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gear_constants.h"
#include "gear_core.h"

/* ---- the propagator key ---------------------------------------------------------------------- */
double gear_step_key(double h)
{
    char text[40];
    snprintf(text, sizeof text, "%.9g", h);
    return strtod(text, NULL);
}

/* ---- arrays ---------------------------------------------------------------------------------- */
int gear_alloc_arrays(int count, double **const slot[], const size_t n[])
{
    int k, rc = 0;
    for (k = 0; k < count; k++)
        if (!(*slot[k] = (double *)calloc(n[k], sizeof(double))))
            rc = -1;
    return rc;
}

void gear_free_arrays(int count, double **const slot[])
{
    int k;
    for (k = 0; k < count; k++) {
        free(*slot[k]);
        *slot[k] = NULL;
    }
}

/* ---- the rigid acceleration ------------------------------------------------------------------ */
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
static double rigid_acceleration(const GearCore *g, const double tau[3])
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

/* ---- geometry and the initial state ---------------------------------------------------------- */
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

/* x = M^-1 b for the 3 x 3 row-major M by Gaussian elimination with partial pivoting (as LAPACK's
 * dgesv, numpy.linalg.solve); M and b are overwritten */
static void solve3(double M[3][3], double b[3], double x[3])
{
    int i, j, k;
    for (k = 0; k < 3; k++) {
        int piv = k;
        for (i = k + 1; i < 3; i++)
            if (fabs(M[i][k]) > fabs(M[piv][k]))
                piv = i;
        if (piv != k) {
            for (j = 0; j < 3; j++) {
                const double t = M[k][j];
                M[k][j] = M[piv][j];
                M[piv][j] = t;
            }
            {
                const double t = b[k];
                b[k] = b[piv];
                b[piv] = t;
            }
        }
        for (i = k + 1; i < 3; i++) {
            const double l = M[i][k] / M[k][k];
            for (j = k + 1; j < 3; j++)
                M[i][j] -= l * M[k][j];
            b[i] -= l * b[k];
        }
    }
    for (i = 2; i >= 0; i--) {
        double s = b[i];
        for (j = i + 1; j < 3; j++)
            s -= M[i][j] * x[j];
        x[i] = s / M[i][i];
    }
}

static int sign_of(double x)
{
    return x > 0.0 ? 1 : (x < 0.0 ? -1 : 0);
}

/* the tooth forces of the quasi-static state of the torques tau0 at the initial speeds with the losses
 * (Losses.quasi_static_forces): [G_eff | M u0] (F, a) = tau0 - bearing torques, G_eff with the
 * efficiencies of the gears that receive power in the lossless state's force directions */
static void lossy_static_forces(const GearParameters *p, const double r[4], const double m[3], const double u0[3],
                                double m_r, double F[2])
{
    const double *w = p->omega0;
    double rhs[3], F0[2], M[3][3] = {{r[0], 0.0, 0.0}, {-r[1], r[2], 0.0}, {0.0, -r[3], 0.0}}, x[3];
    GearLossyGear gears[4];
    int k, n = gear_lossy_gears(p, gears);
    for (k = 0; k < 3; k++)
        rhs[k] = p->tau0[k] - (p->bearing_viscous[k] * w[k]
                               + copysign(p->bearing_coulomb[k], w[k]) * (double)(w[k] != 0.0));
    static_forces(r, m, u0, m_r, rhs, F0);
    for (k = 0; k < n; k++)
        if (gear_gear_active(&gears[k], sign_of(w[gears[k].shaft]), sign_of(F0[gears[k].mesh])))
            M[gears[k].shaft][gears[k].mesh] *= 1.0 - gears[k].loss;
    for (k = 0; k < 3; k++)
        M[k][2] = m[k] * u0[k];
    solve3(M, rhs, x);
    F[0] = x[0];
    F[1] = x[1];
}

/* delta0 of the quasi-static state of the static forces F with a nonlinear mesh
 * (ContactStepper._quasi_static_deflection): F through the flank it loads, at the stiffness level
 * and the transmission error of the initial roll positions (from the angles of the geometric
 * deflections) */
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
    if (p->start_quasi_static != 0.0) {
        double F[2];
        if (gear_lossless(p))
            static_forces(x->r, m, u0, m_r, p->tau0, F);
        else
            lossy_static_forces(p, x->r, m, u0, m_r, F);
        if (gear_mesh_is_linear(p) && gear_lossless(p)) {   /* MemoryStepper; else ContactStepper's */
            x->delta0[0] += F[0] / p->c[0];
            x->delta0[1] += F[1] / p->c[1];
        } else {
            quasi_static_contact(p, x, F);
        }
    }
}

int gear_lossy_gears(const GearParameters *p, GearLossyGear gears[4])
{
    int i, n = 0;
    for (i = 0; i < 2; i++) {   /* mesh i: the driver on shaft i, the driven gear on shaft i + 1 (DRIVERS) */
        if (p->efficiency[i] < 1.0) {
            gears[n].mesh = i;
            gears[n].shaft = i + 1;
            gears[n].driven = 1;
            gears[n++].loss = 1.0 - p->efficiency[i];
        }
        if (p->efficiency_reverse[i] < 1.0) {
            gears[n].mesh = i;
            gears[n].shaft = i;
            gears[n].driven = 0;
            gears[n++].loss = 1.0 - p->efficiency_reverse[i];
        }
    }
    return n;
}

int gear_gear_active(const GearLossyGear *gear, int direction, int force_sign)
{
    return force_sign != 0 && force_sign == (gear->driven ? direction : -direction);
}

int gear_lossless(const GearParameters *p)
{
    int k;
    for (k = 0; k < 2; k++)
        if (p->efficiency[k] != 1.0 || p->efficiency_reverse[k] != 1.0)
            return 0;
    for (k = 0; k < 3; k++)
        if (p->bearing_viscous[k] != 0.0 || p->bearing_coulomb[k] != 0.0)
            return 0;
    return 1;
}

/* ---- the core -------------------------------------------------------------------------------- */
double gear_rigid_acceleration(GearCore *g, const double tau[3])
{
    if (!g->f_valid || tau[0] != g->f_tau[0] || tau[1] != g->f_tau[1] || tau[2] != g->f_tau[2]) {
        g->f = rigid_acceleration(g, tau);
        memcpy(g->f_tau, tau, sizeof g->f_tau);
        g->f_valid = 1;
    }
    return g->f;
}

int gear_core_init(GearCore *g, const GearParameters *p, GearKernel kern[2])
{
    double m[3], Qi[2][2], det, fastest, w[2];
    int i, j;
    base_radii(p, g->r);
    mass_diagonal(p, m);
    coupling(g->r, m, g->Q);
    det = g->Q[0][0] * g->Q[1][1] - g->Q[0][1] * g->Q[1][0];
    Qi[0][0] = g->Q[1][1] / det; Qi[1][1] = g->Q[0][0] / det;
    Qi[0][1] = -g->Q[0][1] / det; Qi[1][0] = -g->Q[1][0] / det;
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
    gear_static_force_map(g->r, g->mass, g->u0, g->m_r, g->static_map);
    gear_frequencies(p, w);
    fastest = w[1] > GEAR_FASTEST_FLOOR ? w[1] : GEAR_FASTEST_FLOOR;
    for (i = 0; i < 2; i++)
        if (gear_kernel_build(&kern[i], p->alpha[i], p->tolerance, fastest, GEAR_HORIZON) != 0)
            return -1;
    g->ne = 4 + kern[0].n + kern[1].n;
    g->simd = gear_simd_detect();
    return 0;
}

/* ---- the work of the held torques ------------------------------------------------------------- */
double gear_work_done(const GearWork *w, const double theta[3])
{
    const double *a = w->tau, *b = w->theta_run;
    if (!w->valid)
        return 0.0;
    return w->runs + (a[0] * (theta[0] - b[0]) + a[1] * (theta[1] - b[1]) + a[2] * (theta[2] - b[2]));
}

void gear_work_step(GearWork *w, const double tau[3], const double theta[3])
{
    if (!w->valid || tau[0] != w->tau[0] || tau[1] != w->tau[1] || tau[2] != w->tau[2]) {
        w->runs = gear_work_done(w, w->theta);
        memcpy(w->tau, tau, sizeof w->tau);
        memcpy(w->theta_run, w->theta, sizeof w->theta_run);
        w->valid = 1;
    }
    memcpy(w->theta, theta, sizeof w->theta);
}

/* runs, valid, tau (3), theta_run (3), theta (3) */
void gear_work_save(const GearWork *w, double out[GEAR_WORK_STATE])
{
    out[0] = w->runs;
    out[1] = w->valid;
    memcpy(out + 2, w->tau, sizeof w->tau);
    memcpy(out + 5, w->theta_run, sizeof w->theta_run);
    memcpy(out + 8, w->theta, sizeof w->theta);
}

int gear_work_load(GearWork *w, const double in[GEAR_WORK_STATE])
{
    if (!(in[1] == 0.0 || in[1] == 1.0))
        return -1;
    w->runs = in[0];
    w->valid = in[1] != 0.0;
    memcpy(w->tau, in + 2, sizeof w->tau);
    memcpy(w->theta_run, in + 5, sizeof w->theta_run);
    memcpy(w->theta, in + 8, sizeof w->theta);
    return 0;
}
