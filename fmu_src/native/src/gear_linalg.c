/* Linear algebra, the bottom layer (as fracgear.solvers.linalg): the dot product, the column-wise
 * matrix-vector product of the steps and the matrix exponential. Calls nothing but libc and libm.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "gear_linalg.h"

/* ---- products -------------------------------------------------------------------------------- */
double gear_dot(int n, const double *a, const double *b)
{
    double s = 0.0;
    int i;
    for (i = 0; i < n; i++)
        s += a[i] * b[i];
    return s;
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

/* the entry of the steppers (a plain function: an exported ifunc would escape -fvisibility=hidden) */
void gear_axpy_matvec(int rows, int cols, const double *restrict AT, const double *restrict x,
                      double *restrict y)
{
    axpy_matvec(rows, cols, AT, x, y);
}

/* ---- matrix exponential ---------------------------------------------------------------------- */
/* The matrix exponential by scaling and squaring with diagonal Pade approximants.
 *
 * Algorithm 2.3 of N. J. Higham, "The scaling and squaring method for the matrix exponential
 * revisited", SIAM J. Matrix Anal. Appl. 26(4), 1179-1193 (2005): with the 1-norm of A, the
 * lowest Pade degree m in {3, 5, 7, 9} whose theta_m bounds the norm (backward error below the
 * unit roundoff of double), otherwise degree 13 after scaling A by 2^-s, s = ceil(log2(|A|_1 /
 * theta_13)), and s squarings. The Pade denominator is factorised by LU with partial pivoting and
 * the solution refined once; the refinement residual and the squarings use products accurate to
 * twice the working precision (matmul_dot2): on the gear's propagators the error is ~7e-15 of each
 * column's largest entry (plain double arithmetic: ~4e-14, scipy.linalg.expm: 1e-14 to 6e-14).
 * Before that, A is balanced by a diagonal similarity D^-1 A D with powers of 2 (exact in floating
 * point; Parlett & Reinsch 1969, as LAPACK dgebal): the gear's elastic system mixes deflections
 * (~1e-5 m) with rates, so its unbalanced norm is ~1e4 and would need ~13 squarings that lose
 * digits; balanced, the norm is ~ the largest rate times h. expm(A) = D expm(D^-1 A D) D^-1.
 * Plain loops, no BLAS: this runs once per step size at initialisation, not per step.
 */
static const double THETA[5] = {1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
                                2.097847961257068e0, 5.371920351148152e0};
static const double B3[4] = {120.0, 60.0, 12.0, 1.0};
static const double B5[6] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
static const double B7[8] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0};
static const double B9[10] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                              2162160.0, 110880.0, 3960.0, 90.0, 1.0};
static const double B13[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                               1187353796428800.0, 129060195264000.0, 10559470521600.0,
                               670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
                               960960.0, 16380.0, 182.0, 1.0};

/* C = A B (n x n, row-major); C must not alias A or B */
static void matmul(int n, const double *A, const double *B, double *C)
{
    int i, j, k;
    for (i = 0; i < n; i++) {
        double *c = C + (size_t)i * n;
        for (j = 0; j < n; j++)
            c[j] = 0.0;
        for (k = 0; k < n; k++) {
            const double a = A[(size_t)i * n + k];
            const double *b = B + (size_t)k * n;
            if (a == 0.0)
                continue;
            for (j = 0; j < n; j++)
                c[j] += a * b[j];
        }
    }
}

/* C = A B with every entry accurate as if computed in twice the working precision (Ogita, Rump &
 * Oishi's Dot2: error-free products by Veltkamp's split, compensated sums); BT is B transposed.
 * Used for the squarings, where plain products would amplify their rounding errors 2^s-fold. */
static void matmul_dot2(int n, const double *A, const double *BT, double *C)
{
    const double split = 134217729.0;   /* 2^27 + 1 */
    int i, j, k;
    for (i = 0; i < n; i++) {
        const double *a = A + (size_t)i * n;
        for (j = 0; j < n; j++) {
            const double *b = BT + (size_t)j * n;
            double s = 0.0, c = 0.0;
            for (k = 0; k < n; k++) {
                const double x = a[k], y = b[k], p = x * y;
                double t, z, xh, yh, e, q;
                if (x == 0.0 || y == 0.0)
                    continue;
                t = split * x; xh = t - (t - x);
                t = split * y; yh = t - (t - y);
                e = ((xh * yh - p) + xh * (y - yh) + (x - xh) * yh) + (x - xh) * (y - yh);
                t = s + p;
                z = t - s;
                q = (s - (t - z)) + (p - z);
                s = t;
                c += q + e;
            }
            C[(size_t)i * n + j] = s + c;
        }
    }
}

static void transpose(int n, const double *A, double *AT)
{
    size_t r, q;
    for (r = 0; r < (size_t)n; r++)
        for (q = 0; q < (size_t)n; q++)
            AT[q * n + r] = A[r * n + q];
}

static double norm1(int n, const double *A)
{
    double best = 0.0;
    int i, j;
    for (j = 0; j < n; j++) {
        double s = 0.0;
        for (i = 0; i < n; i++)
            s += fabs(A[(size_t)i * n + j]);
        if (s > best || s != s)
            best = s;
    }
    return best;
}

/* Solve Q X = R in place (R becomes X; Q is destroyed): LU with partial pivoting. */
static void solve(int n, double *Q, double *R)
{
    int i, j, k;
    for (k = 0; k < n; k++) {
        int p = k;
        double big = fabs(Q[(size_t)k * n + k]);
        for (i = k + 1; i < n; i++)
            if (fabs(Q[(size_t)i * n + k]) > big) {
                big = fabs(Q[(size_t)i * n + k]);
                p = i;
            }
        if (p != k) {
            for (j = 0; j < n; j++) {
                double t = Q[(size_t)k * n + j];
                Q[(size_t)k * n + j] = Q[(size_t)p * n + j];
                Q[(size_t)p * n + j] = t;
                t = R[(size_t)k * n + j];
                R[(size_t)k * n + j] = R[(size_t)p * n + j];
                R[(size_t)p * n + j] = t;
            }
        }
        for (i = k + 1; i < n; i++) {
            const double f = Q[(size_t)i * n + k] / Q[(size_t)k * n + k];
            if (f == 0.0)
                continue;
            Q[(size_t)i * n + k] = f;
            for (j = k + 1; j < n; j++)
                Q[(size_t)i * n + j] -= f * Q[(size_t)k * n + j];
            for (j = 0; j < n; j++)
                R[(size_t)i * n + j] -= f * R[(size_t)k * n + j];
        }
    }
    for (k = n - 1; k >= 0; k--) {
        const double d = Q[(size_t)k * n + k];
        for (j = 0; j < n; j++)
            R[(size_t)k * n + j] /= d;
        for (i = 0; i < k; i++) {
            const double f = Q[(size_t)i * n + k];
            if (f == 0.0)
                continue;
            for (j = 0; j < n; j++)
                R[(size_t)i * n + j] -= f * R[(size_t)k * n + j];
        }
    }
}

/* out = sum_k c[k] P[k] (+ c0 I); P[k] are n x n */
static void combine(int n, double *out, int terms, const double *const *P, const double *c, double c0)
{
    size_t i, nn = (size_t)n * n;
    int k;
    for (i = 0; i < nn; i++) {
        double s = 0.0;
        for (k = 0; k < terms; k++)
            s += c[k] * P[k][i];
        out[i] = s;
    }
    for (i = 0; i < (size_t)n; i++)
        out[i * n + i] += c0;
}

/* D^-1 A D in place with d[i] powers of 2 (row i scaled by 1/d[i], column i by d[i]) */
static void balance(int n, double *A, double *d)
{
    int i, j, done = 0, sweeps = 0;
    for (i = 0; i < n; i++)
        d[i] = 1.0;
    while (!done && sweeps++ < 100) {
        done = 1;
        for (i = 0; i < n; i++) {
            double c = 0.0, r = 0.0, g, f = 1.0, s;
            for (j = 0; j < n; j++)
                if (j != i) {
                    c += fabs(A[(size_t)j * n + i]);
                    r += fabs(A[(size_t)i * n + j]);
                }
            if (c == 0.0 || r == 0.0 || !isfinite(c) || !isfinite(r))
                continue;
            s = c + r;
            g = r / 2.0;
            while (c < g && f < 0x1p500) {
                f *= 2.0;
                c *= 4.0;
            }
            g = r * 2.0;
            while (c >= g && f > 0x1p-500) {
                f /= 2.0;
                c /= 4.0;
            }
            if ((c + r) / f < 0.95 * s) {
                done = 0;
                d[i] *= f;
                for (j = 0; j < n; j++) {
                    A[(size_t)i * n + j] /= f;
                    A[(size_t)j * n + i] *= f;
                }
            }
        }
    }
}

/* out = A6 (b_{o+12} A6 + b_{o+10} A4 + b_{o+8} A2) + b_{o+6} A6 + b_{o+4} A4 + b_{o+2} A2 + b_o I of
 * the degree-13 coefficients b (P3 = A6, A4, A2): o = 1 gives U / A, o = 0 gives V. T, T2: scratch
 * (out may be T: T is read before out is written) */
static void pade13_half(int n, const double *const *P3, int o, double *out, double *T, double *T2)
{
    const size_t nn = (size_t)n * n;
    double c[3];
    size_t i;
    c[0] = B13[12 + o]; c[1] = B13[10 + o]; c[2] = B13[8 + o];
    combine(n, T, 3, P3, c, 0.0);
    matmul(n, P3[0], T, T2);
    c[0] = B13[6 + o]; c[1] = B13[4 + o]; c[2] = B13[2 + o];
    combine(n, out, 3, P3, c, B13[o]);
    for (i = 0; i < nn; i++)
        out[i] += T2[i];
}

int gear_expm(int n, const double *A0, double *E)
{
    size_t nn = (size_t)n * n, i;
    double *buf = (double *)malloc(sizeof(double) * (nn * 8 + (size_t)n));
    double *A, *A2, *A4, *A6, *U, *V, *T, *T2, *d;
    double nrm;
    int s = 0, m, k;
    if (!buf)
        return -1;
    A = buf; A2 = A + nn; A4 = A2 + nn; A6 = A4 + nn; U = A6 + nn; V = U + nn; T = V + nn; T2 = T + nn;
    d = T2 + nn;
    memcpy(A, A0, sizeof(double) * nn);
    balance(n, A, d);
    nrm = norm1(n, A);
    for (m = 0; m < 4; m++)
        if (nrm <= THETA[m])
            break;
    if (m == 4 && nrm > THETA[4]) {
        s = (int)ceil(log2(nrm / THETA[4]));
        if (s < 0)
            s = 0;
        if (s > 1100)
            s = 1100;   /* non-finite or absurd norms: the result is not finite either */
        for (i = 0; i < nn; i++)
            A[i] = ldexp(A[i], -s);
    }
    matmul(n, A, A, A2);
    if (m < 4) {
        /* degree 3, 5, 7 or 9: U = A sum_k b_{2k+1} A^{2k}, V = sum_k b_{2k} A^{2k} */
        static const double *const BS[4] = {B3, B5, B7, B9};
        const double *b = BS[m];
        const int deg = 3 + 2 * m;
        const double *P[4];
        double cu[4], cv[4];
        int terms = 0;
        P[terms++] = A2;
        if (deg >= 5) { matmul(n, A2, A2, A4); P[terms++] = A4; }
        if (deg >= 7) { matmul(n, A4, A2, A6); P[terms++] = A6; }
        if (deg >= 9) { matmul(n, A6, A2, T2); P[terms++] = T2; }   /* A^8 */
        for (k = 0; k < terms; k++) {
            cu[k] = b[2 * k + 3];
            cv[k] = b[2 * k + 2];
        }
        combine(n, T, terms, P, cu, b[1]);
        matmul(n, A, T, U);
        combine(n, V, terms, P, cv, b[0]);
    } else {
        const double *P3[3];
        matmul(n, A2, A2, A4);
        matmul(n, A4, A2, A6);
        P3[0] = A6; P3[1] = A4; P3[2] = A2;
        pade13_half(n, P3, 1, T, T, T2);
        matmul(n, A, T, U);
        pade13_half(n, P3, 0, V, T, T2);
    }
    /* (V - U) E = (V + U), refined once: R = (V + U) - (V - U) E in twice the precision (Dot2),
     * E += (V - U)^-1 R. The denominator of degree 13 at norm ~5 is ill-conditioned enough that the
     * plain LU solution carries ~4e-14 relative errors; refined, ~6e-15. A2, A4, A6 are free now. */
    for (i = 0; i < nn; i++) {
        A2[i] = T[i] = V[i] - U[i];
        A4[i] = E[i] = V[i] + U[i];
    }
    solve(n, T, E);
    transpose(n, E, A6);
    matmul_dot2(n, A2, A6, T);
    for (i = 0; i < nn; i++) {
        A4[i] -= T[i];
        T[i] = V[i] - U[i];
    }
    solve(n, T, A4);
    for (i = 0; i < nn; i++)
        E[i] += A4[i];
    for (k = 0; k < s; k++) {
        transpose(n, E, T2);
        matmul_dot2(n, E, T2, T);
        memcpy(E, T, sizeof(double) * nn);
    }
    for (k = 0; k < n; k++) {   /* undo the balancing: E <- D E D^-1 */
        int j;
        for (j = 0; j < n; j++)
            E[(size_t)k * n + j] *= d[k] / d[j];
    }
    free(buf);
    return 0;
}
