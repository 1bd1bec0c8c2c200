/* Sum-of-exponentials kernel of the Caputo derivative, as fracgear.solvers.kernels.soe_kernel builds it
 * (uses gear_linalg.c).
 *
 * For 0 < alpha < 1: t^-alpha / Gamma(1 - alpha) = (sin(pi alpha)/pi) int_0^inf z^(alpha-1) e^(-z t) dz;
 * with z = e^x the trapezoid rule in x (step h = pi^2 / ln(1/tol)) on the band [z_lo, z_hi], and the
 * trapezoid nodes beyond the band (the two geometric tails) condensed into 3-node Gauss-Radau rules
 * with a fixed node at 0 (slow tail: a spring on delta - delta(0)) and at 1/z = 0 (fast tail: a dashpot).
 */
#include <math.h>
#include <stdlib.h>

#include "gear_constants.h"
#include "gear_kernel.h"
#include "gear_linalg.h"

#if GEAR_RADAU_NODES != 3
#error "eig3 and the arrays of radau_at_zero are written for 3-node rules (fracgear.solvers.kernels.RADAU_NODES)"
#endif

#define PI 3.14159265358979323846

/* Eigen-decomposition of the symmetric 3 x 3 matrix A (cyclic Jacobi): eigenvalues ascending in
 * lam, first components of the unit eigenvectors in v0. */
static void eig3(double A[3][3], double lam[3], double v0[3])
{
    double V[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    int sweep, p, q, k, i, j;
    for (sweep = 0; sweep < 60; sweep++) {
        double off = fabs(A[0][1]) + fabs(A[0][2]) + fabs(A[1][2]);
        if (off == 0.0)
            break;
        for (p = 0; p < 2; p++) {
            for (q = p + 1; q < 3; q++) {
                double apq = A[p][q], theta, t, c, s;
                if (apq == 0.0)
                    continue;
                if (fabs(apq) < 1e-300 || (sweep > 3 && fabs(apq) <= 1e-18 * (fabs(A[p][p]) + fabs(A[q][q])))) {
                    A[p][q] = A[q][p] = 0.0;
                    continue;
                }
                theta = (A[q][q] - A[p][p]) / (2.0 * apq);
                t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                c = 1.0 / sqrt(t * t + 1.0);
                s = t * c;
                for (k = 0; k < 3; k++) { /* A <- A J */
                    double akp = A[k][p], akq = A[k][q];
                    A[k][p] = c * akp - s * akq;
                    A[k][q] = s * akp + c * akq;
                }
                for (k = 0; k < 3; k++) { /* A <- J' A */
                    double apk = A[p][k], aqk = A[q][k];
                    A[p][k] = c * apk - s * aqk;
                    A[q][k] = s * apk + c * aqk;
                }
                A[p][q] = A[q][p] = 0.0;
                for (k = 0; k < 3; k++) {
                    double vkp = V[k][p], vkq = V[k][q];
                    V[k][p] = c * vkp - s * vkq;
                    V[k][q] = s * vkp + c * vkq;
                }
            }
        }
    }
    for (i = 0; i < 3; i++) {
        lam[i] = A[i][i];
        v0[i] = V[0][i];
    }
    for (i = 0; i < 2; i++) /* sort ascending */
        for (j = 0; j < 2 - i; j++)
            if (lam[j] > lam[j + 1]) {
                double t = lam[j]; lam[j] = lam[j + 1]; lam[j + 1] = t;
                t = v0[j]; v0[j] = v0[j + 1]; v0[j + 1] = t;
            }
}

/* m-node Gauss-Radau rule with a fixed node at 0 for the measure sum_k v_k delta(x - x_k), x_k > 0:
 * the Gauss rule (Lanczos with full reorthogonalisation) of the measure x v, whose weights divided by
 * the nodes are the free Radau weights; the fixed node takes the rest of the mass. work: (m + 1) K doubles.
 * Returns the weight at 0. */
static double radau_at_zero(int K, const double *x, const double *v, double nodes[3], double weights[3],
                            double *work)
{
    const int m = GEAR_RADAU_NODES;
    double *u = work, *Q = work + K;
    double diag[3], off[2], T[3][3] = {{0}}, v0[3], usum = 0.0, vsum = 0.0, wsum = 0.0;
    int i, j, l;
    for (i = 0; i < K; i++) {
        u[i] = x[i] * v[i];
        usum += u[i];
        vsum += v[i];
    }
    for (i = 0; i < K; i++)
        Q[i] = sqrt(u[i] / usum);
    for (j = 0; j < m; j++) {
        const double *qj = Q + (size_t)j * K;
        double *wj = (j < m - 1) ? Q + (size_t)(j + 1) * K : u; /* u is no longer needed at j = m-1 */
        for (i = 0; i < K; i++)
            wj[i] = x[i] * qj[i];
        diag[j] = gear_dot(K, qj, wj);
        for (l = 0; l <= j; l++) {
            const double *ql = Q + (size_t)l * K;
            double c = gear_dot(K, ql, wj);
            for (i = 0; i < K; i++)
                wj[i] -= c * ql[i];
        }
        if (j < m - 1) {
            off[j] = sqrt(gear_dot(K, wj, wj));
            for (i = 0; i < K; i++)
                wj[i] /= off[j];
        }
    }
    for (j = 0; j < m; j++)
        T[j][j] = diag[j];
    for (j = 0; j < m - 1; j++)
        T[j][j + 1] = T[j + 1][j] = off[j];
    eig3(T, nodes, v0);
    for (j = 0; j < m; j++) {
        weights[j] = usum * v0[j] * v0[j] / nodes[j];
        wsum += weights[j];
    }
    return vsum - wsum;
}

int gear_kernel_build(GearKernel *k, double alpha, double tolerance, double fastest, double horizon)
{
    const int m = GEAR_RADAU_NODES;
    double s, tol, h, z_lo, z_hi, rest_slow, rest_fast, zs[3], ws[3], yf[3], vf[3], spring, dashpot, lzlo;
    double *buf, *x_slow, *x_fast, *w_slow, *v_fast, *ex_slow, *ex_fast, *work;
    int n, K, i;
    k->n = 0;
    k->rates = k->weights = NULL;
    if (alpha < GEAR_ALPHA_EDGE_0) {
        k->spring = 1.0;
        k->dashpot = 0.0;
        return 0;
    }
    if (alpha > 1.0 - GEAR_ALPHA_EDGE_1) {
        k->spring = 0.0;
        k->dashpot = 1.0;
        return 0;
    }
    s = sin(PI * alpha) / PI;
    tol = tolerance / 10.0;
    h = PI * PI / log(1.0 / tol);
    z_lo = pow(tol, 1.0 / (2 * m + 1)) / horizon;
    z_hi = fastest * pow(tol, -1.0 / (2 * m + 1));
    n = (int)ceil(log(z_hi / z_lo) / h);
    if (n < 2)
        n = 2;
    K = (int)ceil(80.0 / h);
    buf = (double *)malloc(sizeof(double) * (size_t)K * (6 + 4));
    k->rates = (double *)malloc(sizeof(double) * (size_t)(n + 2 * m));
    k->weights = (double *)malloc(sizeof(double) * (size_t)(n + 2 * m));
    if (!buf || !k->rates || !k->weights) {
        free(buf);
        gear_kernel_free(k);
        return -1;
    }
    x_slow = buf;
    x_fast = buf + K;
    w_slow = buf + 2 * K;
    v_fast = buf + 3 * K;
    ex_slow = buf + 4 * K;
    ex_fast = buf + 5 * K;
    work = buf + 6 * K;
    lzlo = log(z_lo);
    for (i = 0; i < K; i++) {
        double x0 = lzlo + h * 0.5, xn = lzlo + h * ((double)(n - 1) + 0.5);
        x_slow[i] = x0 - h * (double)(i + 1);
        x_fast[i] = xn + h * (double)(i + 1);
        w_slow[i] = s * h * exp(alpha * x_slow[i]);
        v_fast[i] = s * h * exp((alpha - 1.0) * x_fast[i]); /* w/z of the fast nodes */
        ex_slow[i] = exp(x_slow[i]);
        ex_fast[i] = exp(-x_fast[i]);
    }
    rest_slow = w_slow[K - 1] * exp(-alpha * h) / -expm1(-alpha * h);
    rest_fast = v_fast[K - 1] * exp((alpha - 1.0) * h) / -expm1((alpha - 1.0) * h);
    spring = radau_at_zero(K, ex_slow, w_slow, zs, ws, work);
    dashpot = radau_at_zero(K, ex_fast, v_fast, yf, vf, work);
    for (i = 0; i < m; i++) {
        k->rates[i] = zs[i];
        k->weights[i] = ws[i];
    }
    for (i = 0; i < n; i++) {
        double x = lzlo + h * ((double)i + 0.5);
        k->rates[m + i] = exp(x);
        k->weights[m + i] = s * h * exp(alpha * x);
    }
    for (i = 0; i < m; i++) {
        k->rates[m + n + i] = 1.0 / yf[i];
        k->weights[m + n + i] = vf[i] / yf[i];
    }
    k->n = n + 2 * m;
    k->spring = spring + rest_slow;
    k->dashpot = dashpot + rest_fast;
    free(buf);
    return 0;
}

void gear_kernel_free(GearKernel *k)
{
    free(k->rates);
    free(k->weights);
    k->rates = k->weights = NULL;
    k->n = 0;
}

int gear_kernel_dissipates(const GearKernel *k, double c_alpha)
{
    int j, any = k->dashpot > 0.0;
    for (j = 0; j < k->n; j++)
        any |= k->weights[j] * k->rates[j] > 0.0;
    return c_alpha > 0.0 && any;
}
