/* Linear algebra, the bottom layer (as fracgear.solvers.linalg): the dot product, the column-wise
 * matrix-vector product of the steps and the matrix exponential. Calls nothing but libc and libm.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "gear_constants.h"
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
 * any vector width gives the same result. On x86-64 (GCC, clang, zig) the body is compiled twice:
 * for the baseline (no -march: the binary stays portable) and for AVX2 (4-wide vectors), chosen by
 * the instance's GearSimd. A manual choice, not an ifunc clone: zig's runtime has no CPU detection,
 * and CPUID needs no runtime library. */
#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__)
#define GEAR_X86_DISPATCH 1
#include <cpuid.h>
#endif

static inline __attribute__((always_inline)) void axpy_body(int rows, int cols, const double *restrict AT,
                                                            const double *restrict x, double *restrict y)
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

static void axpy_baseline(int rows, int cols, const double *restrict AT, const double *restrict x,
                          double *restrict y)
{
    axpy_body(rows, cols, AT, x, y);
}

#ifdef GEAR_X86_DISPATCH
__attribute__((target("avx2"))) static void axpy_avx2(int rows, int cols, const double *restrict AT,
                                                      const double *restrict x, double *restrict y)
{
    axpy_body(rows, cols, AT, x, y);
}
#endif

/* AVX2: the CPU has it (CPUID leaf 7) and the OS saves the YMM registers (OSXSAVE, XCR0 bits 1 and 2) */
GearSimd gear_simd_detect(void)
{
#ifdef GEAR_X86_DISPATCH
    unsigned a, b, c, d, lo, hi;
    if (__get_cpuid(1, &a, &b, &c, &d) && (c & bit_OSXSAVE) && (c & bit_AVX)) {
        __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
        if ((lo & 6u) == 6u && __get_cpuid_count(7, 0, &a, &b, &c, &d) && (b & bit_AVX2))
            return GEAR_SIMD_AVX2;
    }
#endif
    return GEAR_SIMD_BASELINE;
}

void gear_axpy_matvec(GearSimd simd, int rows, int cols, const double *restrict AT, const double *restrict x,
                      double *restrict y)
{
#ifdef GEAR_X86_DISPATCH
    if (simd == GEAR_SIMD_AVX2) {
        axpy_avx2(rows, cols, AT, x, y);
        return;
    }
#endif
    (void)simd;
    axpy_baseline(rows, cols, AT, x, y);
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

/* ---- eigendecomposition of a real nonsymmetric matrix ---------------------------------------- */
/* Balancing, Hessenberg reduction, shifted QR and eigenvectors, after EISPACK's balanc, orthes and
 * hqr2 as the public-domain JAMA EigenvalueDecomposition has them (Wilkinson & Reinsch, Handbook
 * for Automatic Computation II, 1971), with an iteration limit and non-finite input refused. */

/* LAPACK's safe range of the balancing (dgebal): SFMIN1 = safe minimum / precision = 2^-970 */
#define BAL_SFMIN1 0x1p-970
#define BAL_SFMAX1 0x1p970
#define BAL_SFMIN2 0x1p-969
#define BAL_SFMAX2 0x1p969

/* the Euclidean norm of n entries at stride, scaled against overflow */
static double norm2_strided(int n, const double *x, size_t stride)
{
    double big = 0.0, s = 0.0;
    int i;
    for (i = 0; i < n; i++)
        if (fabs(x[(size_t)i * stride]) > big)
            big = fabs(x[(size_t)i * stride]);
    if (big == 0.0 || !isfinite(big))
        return big;
    for (i = 0; i < n; i++) {
        const double t = x[(size_t)i * stride] / big;
        s += t * t;
    }
    return big * sqrt(s);
}

static double max_abs_strided(int n, const double *x, size_t stride)
{
    double big = 0.0;
    int i;
    for (i = 0; i < n; i++)
        if (fabs(x[(size_t)i * stride]) > big)
            big = fabs(x[(size_t)i * stride]);
    return big;
}

int gear_balance_scaling(int n, double *A, double *d)
{
    int i, j, noconv = 1, sweeps = 0;
    for (i = 0; i < n; i++)
        d[i] = 1.0;
    while (noconv) {
        noconv = 0;
        if (++sweeps > 10000)
            return -1;
        for (i = 0; i < n; i++) {
            double c = norm2_strided(n, A + i, (size_t)n), r = norm2_strided(n, A + (size_t)i * n, 1);
            double ca = max_abs_strided(n, A + i, (size_t)n), ra = max_abs_strided(n, A + (size_t)i * n, 1);
            double f = 1.0, g, s;
            if (c == 0.0 || r == 0.0)
                continue;
            if (!isfinite(c + ca + r + ra))
                return -1;
            g = r / 2.0;
            s = c + r;
            while (c < g && fmax(f, fmax(c, ca)) < BAL_SFMAX2 && fmin(r, fmin(g, ra)) > BAL_SFMIN2) {
                f *= 2.0;
                c *= 2.0;
                ca *= 2.0;
                r /= 2.0;
                g /= 2.0;
                ra /= 2.0;
            }
            g = c / 2.0;
            while (g >= r && fmax(r, ra) < BAL_SFMAX2 && fmin(fmin(f, c), fmin(g, ca)) > BAL_SFMIN2) {
                f /= 2.0;
                c /= 2.0;
                g /= 2.0;
                ca /= 2.0;
                r *= 2.0;
                ra *= 2.0;
            }
            if (c + r >= 0.95 * s)
                continue;
            if (f < 1.0 && d[i] < 1.0 && f * d[i] <= BAL_SFMIN1)
                continue;
            if (f > 1.0 && d[i] > 1.0 && d[i] >= BAL_SFMAX1 / f)
                continue;
            d[i] *= f;
            noconv = 1;
            for (j = 0; j < n; j++) {
                A[(size_t)i * n + j] *= 1.0 / f;
                A[(size_t)j * n + i] *= f;
            }
        }
    }
    return 0;
}

/* Hessenberg form by Householder similarities (orthes) and the accumulated transformation
 * (ortran): H (n x n, in place) = V' A V; ort: n scratch */
#define H_(r, q) H[(size_t)(r) * ld + (size_t)(q)]
#define V_(r, q) V[(size_t)(r) * ld + (size_t)(q)]

static void hessenberg(int n, double *H, double *V, double *ort)
{
    const size_t ld = (size_t)n;
    const int high = n - 1;
    int m, i, j;
    for (m = 1; m <= high - 1; m++) {
        double scale = 0.0, h = 0.0, g;
        for (i = m; i <= high; i++)
            scale += fabs(H_(i, m - 1));
        if (scale == 0.0)
            continue;
        for (i = high; i >= m; i--) {
            ort[i] = H_(i, m - 1) / scale;
            h += ort[i] * ort[i];
        }
        g = sqrt(h);
        if (ort[m] > 0)
            g = -g;
        h -= ort[m] * g;
        ort[m] -= g;
        /* H = (I - u u'/h) H (I - u u'/h) */
        for (j = m; j < n; j++) {
            double f = 0.0;
            for (i = high; i >= m; i--)
                f += ort[i] * H_(i, j);
            f /= h;
            for (i = m; i <= high; i++)
                H_(i, j) -= f * ort[i];
        }
        for (i = 0; i <= high; i++) {
            double f = 0.0;
            for (j = high; j >= m; j--)
                f += ort[j] * H_(i, j);
            f /= h;
            for (j = m; j <= high; j++)
                H_(i, j) -= f * ort[j];
        }
        ort[m] *= scale;
        H_(m, m - 1) = scale * g;
    }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            V_(i, j) = i == j ? 1.0 : 0.0;
    for (m = high - 1; m >= 1; m--) {
        if (H_(m, m - 1) == 0.0)
            continue;
        for (i = m + 1; i <= high; i++)
            ort[i] = H_(i, m - 1);
        for (j = m; j <= high; j++) {
            double g = 0.0;
            for (i = m; i <= high; i++)
                g += ort[i] * V_(i, j);
            g = (g / ort[m]) / H_(m, m - 1);   /* double division avoids possible underflow */
            for (i = m; i <= high; i++)
                V_(i, j) += g * ort[i];
        }
    }
}

/* (xr + i xi) / (yr + i yi) (Smith) */
static void cdiv(double xr, double xi, double yr, double yi, double *zr, double *zi)
{
    double r, d;
    if (fabs(yr) > fabs(yi)) {
        r = yi / yr;
        d = yr + r * yi;
        *zr = (xr + r * xi) / d;
        *zi = (xi - r * xr) / d;
    } else {
        r = yr / yi;
        d = yi + r * yr;
        *zr = (r * xr + xi) / d;
        *zi = (r * xi - xr) / d;
    }
}

/* Schur form of the Hessenberg H by the shifted (Francis double shift) QR iteration, the
 * transformations accumulated into V (hqr2, first half); eigenvalues wr + i wi, a complex pair with
 * wi > 0 first. 0, or 1 when an eigenvalue needs more than 30 n iterations in all. */
static int schur(int n, double *H, double *V, double *wr, double *wi, double *norm_out)
{
    const double eps = 0x1p-52;
    const size_t ld = (size_t)n;
    const int nn = n, low = 0, high = n - 1;
    int i, j, k, iter = 0, total = 0;
    double exshift = 0.0, p = 0, q = 0, r = 0, s = 0, z = 0, w, x, y, norm = 0.0;
    for (i = 0; i < nn; i++)
        for (j = i > 0 ? i - 1 : 0; j < nn; j++)
            norm += fabs(H_(i, j));
    *norm_out = norm;
    n = nn - 1;
    while (n >= low) {
        int l = n, m;
        while (l > low) {   /* a single small subdiagonal element */
            s = fabs(H_(l - 1, l - 1)) + fabs(H_(l, l));
            if (s == 0.0)
                s = norm;
            if (fabs(H_(l, l - 1)) < eps * s)
                break;
            l--;
        }
        if (l == n) {   /* one root */
            H_(n, n) += exshift;
            wr[n] = H_(n, n);
            wi[n] = 0.0;
            n--;
            iter = 0;
        } else if (l == n - 1) {   /* two roots */
            w = H_(n, n - 1) * H_(n - 1, n);
            p = (H_(n - 1, n - 1) - H_(n, n)) / 2.0;
            q = p * p + w;
            z = sqrt(fabs(q));
            H_(n, n) += exshift;
            H_(n - 1, n - 1) += exshift;
            x = H_(n, n);
            if (q >= 0) {   /* a real pair */
                z = p >= 0 ? p + z : p - z;
                wr[n - 1] = x + z;
                wr[n] = wr[n - 1];
                if (z != 0.0)
                    wr[n] = x - w / z;
                wi[n - 1] = 0.0;
                wi[n] = 0.0;
                x = H_(n, n - 1);
                s = fabs(x) + fabs(z);
                p = x / s;
                q = z / s;
                r = sqrt(p * p + q * q);
                p /= r;
                q /= r;
                for (j = n - 1; j < nn; j++) {   /* row modification */
                    z = H_(n - 1, j);
                    H_(n - 1, j) = q * z + p * H_(n, j);
                    H_(n, j) = q * H_(n, j) - p * z;
                }
                for (i = 0; i <= n; i++) {   /* column modification */
                    z = H_(i, n - 1);
                    H_(i, n - 1) = q * z + p * H_(i, n);
                    H_(i, n) = q * H_(i, n) - p * z;
                }
                for (i = low; i <= high; i++) {   /* accumulate */
                    z = V_(i, n - 1);
                    V_(i, n - 1) = q * z + p * V_(i, n);
                    V_(i, n) = q * V_(i, n) - p * z;
                }
            } else {   /* a complex pair */
                wr[n - 1] = x + p;
                wr[n] = x + p;
                wi[n - 1] = z;
                wi[n] = -z;
            }
            n -= 2;
            iter = 0;
        } else {   /* no convergence yet: form the shift */
            if (++total > 30 * nn)
                return 1;
            x = H_(n, n);
            y = 0.0;
            w = 0.0;
            if (l < n) {
                y = H_(n - 1, n - 1);
                w = H_(n, n - 1) * H_(n - 1, n);
            }
            if (iter == 10) {   /* Wilkinson's exceptional shift */
                exshift += x;
                for (i = low; i <= n; i++)
                    H_(i, i) -= x;
                s = fabs(H_(n, n - 1)) + fabs(H_(n - 1, n - 2));
                x = y = 0.75 * s;
                w = -0.4375 * s * s;
            }
            if (iter == 30) {   /* MATLAB's exceptional shift */
                s = (y - x) / 2.0;
                s = s * s + w;
                if (s > 0) {
                    s = sqrt(s);
                    if (y < x)
                        s = -s;
                    s = x - w / ((y - x) / 2.0 + s);
                    for (i = low; i <= n; i++)
                        H_(i, i) -= s;
                    exshift += s;
                    x = y = w = 0.964;
                }
            }
            iter++;
            for (m = n - 2; m >= l; m--) {   /* two consecutive small subdiagonal elements */
                z = H_(m, m);
                r = x - z;
                s = y - z;
                p = (r * s - w) / H_(m + 1, m) + H_(m, m + 1);
                q = H_(m + 1, m + 1) - z - r - s;
                r = H_(m + 2, m + 1);
                s = fabs(p) + fabs(q) + fabs(r);
                p /= s;
                q /= s;
                r /= s;
                if (m == l)
                    break;
                if (fabs(H_(m, m - 1)) * (fabs(q) + fabs(r))
                    < eps * (fabs(p) * (fabs(H_(m - 1, m - 1)) + fabs(z) + fabs(H_(m + 1, m + 1)))))
                    break;
            }
            for (i = m + 2; i <= n; i++) {
                H_(i, i - 2) = 0.0;
                if (i > m + 2)
                    H_(i, i - 3) = 0.0;
            }
            for (k = m; k <= n - 1; k++) {   /* the double QR step on rows l..n, columns m..n */
                const int notlast = k != n - 1;
                if (k != m) {
                    p = H_(k, k - 1);
                    q = H_(k + 1, k - 1);
                    r = notlast ? H_(k + 2, k - 1) : 0.0;
                    x = fabs(p) + fabs(q) + fabs(r);
                    if (x == 0.0)
                        continue;
                    p /= x;
                    q /= x;
                    r /= x;
                }
                s = sqrt(p * p + q * q + r * r);
                if (p < 0)
                    s = -s;
                if (s == 0)
                    continue;
                if (k != m)
                    H_(k, k - 1) = -s * x;
                else if (l != m)
                    H_(k, k - 1) = -H_(k, k - 1);
                p += s;
                x = p / s;
                y = q / s;
                z = r / s;
                q /= p;
                r /= p;
                for (j = k; j < nn; j++) {   /* row modification */
                    p = H_(k, j) + q * H_(k + 1, j);
                    if (notlast) {
                        p += r * H_(k + 2, j);
                        H_(k + 2, j) -= p * z;
                    }
                    H_(k, j) -= p * x;
                    H_(k + 1, j) -= p * y;
                }
                for (i = 0; i <= (n < k + 3 ? n : k + 3); i++) {   /* column modification */
                    p = x * H_(i, k) + y * H_(i, k + 1);
                    if (notlast) {
                        p += z * H_(i, k + 2);
                        H_(i, k + 2) -= p * r;
                    }
                    H_(i, k) -= p;
                    H_(i, k + 1) -= p * q;
                }
                for (i = low; i <= high; i++) {   /* accumulate */
                    p = x * V_(i, k) + y * V_(i, k + 1);
                    if (notlast) {
                        p += z * V_(i, k + 2);
                        V_(i, k + 2) -= p * r;
                    }
                    V_(i, k) -= p;
                    V_(i, k + 1) -= p * q;
                }
            }
        }
    }
    return 0;
}

/* The eigenvectors of the quasi-triangular Schur form by back substitution, transformed back by V
 * (hqr2, second half); H is overwritten */
static void schur_vectors(int nn, double *H, double *V, const double *wr, const double *wi, double norm)
{
    const double eps = 0x1p-52;
    const size_t ld = (size_t)nn;
    const int low = 0, high = nn - 1;
    int n, i, j, k;
    double p, q, r = 0, s = 0, t, w, x, y, z = 0;
    if (norm == 0.0)
        return;
    for (n = nn - 1; n >= 0; n--) {
        p = wr[n];
        q = wi[n];
        if (q == 0) {   /* a real vector */
            int l = n;
            H_(n, n) = 1.0;
            for (i = n - 1; i >= 0; i--) {
                w = H_(i, i) - p;
                r = 0.0;
                for (j = l; j <= n; j++)
                    r += H_(i, j) * H_(j, n);
                if (wi[i] < 0.0) {
                    z = w;
                    s = r;
                } else {
                    l = i;
                    if (wi[i] == 0.0) {
                        H_(i, n) = w != 0.0 ? -r / w : -r / (eps * norm);
                    } else {   /* real equations of a 2 x 2 block */
                        x = H_(i, i + 1);
                        y = H_(i + 1, i);
                        q = (wr[i] - p) * (wr[i] - p) + wi[i] * wi[i];
                        t = (x * s - z * r) / q;
                        H_(i, n) = t;
                        H_(i + 1, n) = fabs(x) > fabs(z) ? (-r - w * t) / x : (-s - y * t) / z;
                    }
                    t = fabs(H_(i, n));   /* overflow control */
                    if ((eps * t) * t > 1)
                        for (j = i; j <= n; j++)
                            H_(j, n) /= t;
                }
            }
        } else if (q < 0) {   /* a complex vector (the second of a pair: columns n - 1, n) */
            int l = n - 1;
            if (fabs(H_(n, n - 1)) > fabs(H_(n - 1, n))) {
                H_(n - 1, n - 1) = q / H_(n, n - 1);
                H_(n - 1, n) = -(H_(n, n) - p) / H_(n, n - 1);
            } else {
                cdiv(0.0, -H_(n - 1, n), H_(n - 1, n - 1) - p, q, &H_(n - 1, n - 1), &H_(n - 1, n));
            }
            H_(n, n - 1) = 0.0;
            H_(n, n) = 1.0;
            for (i = n - 2; i >= 0; i--) {
                double ra = 0.0, sa = 0.0, vr, vi;
                for (j = l; j <= n; j++) {
                    ra += H_(i, j) * H_(j, n - 1);
                    sa += H_(i, j) * H_(j, n);
                }
                w = H_(i, i) - p;
                if (wi[i] < 0.0) {
                    z = w;
                    r = ra;
                    s = sa;
                } else {
                    l = i;
                    if (wi[i] == 0) {
                        cdiv(-ra, -sa, w, q, &H_(i, n - 1), &H_(i, n));
                    } else {   /* complex equations of a 2 x 2 block */
                        x = H_(i, i + 1);
                        y = H_(i + 1, i);
                        vr = (wr[i] - p) * (wr[i] - p) + wi[i] * wi[i] - q * q;
                        vi = (wr[i] - p) * 2.0 * q;
                        if (vr == 0.0 && vi == 0.0)
                            vr = eps * norm * (fabs(w) + fabs(q) + fabs(x) + fabs(y) + fabs(z));
                        cdiv(x * r - z * ra + q * sa, x * s - z * sa - q * ra, vr, vi, &H_(i, n - 1), &H_(i, n));
                        if (fabs(x) > fabs(z) + fabs(q)) {
                            H_(i + 1, n - 1) = (-ra - w * H_(i, n - 1) + q * H_(i, n)) / x;
                            H_(i + 1, n) = (-sa - w * H_(i, n) - q * H_(i, n - 1)) / x;
                        } else {
                            cdiv(-r - y * H_(i, n - 1), -s - y * H_(i, n), z, q, &H_(i + 1, n - 1), &H_(i + 1, n));
                        }
                    }
                    t = fmax(fabs(H_(i, n - 1)), fabs(H_(i, n)));   /* overflow control */
                    if ((eps * t) * t > 1)
                        for (j = i; j <= n; j++) {
                            H_(j, n - 1) /= t;
                            H_(j, n) /= t;
                        }
                }
            }
        }
    }
    for (j = nn - 1; j >= low; j--)   /* back to the vectors of the Hessenberg matrix's origin */
        for (i = low; i <= high; i++) {
            z = 0.0;
            for (k = low; k <= (j < high ? j : high); k++)
                z += V_(i, k) * H_(k, j);
            V_(i, j) = z;
        }
#undef H_
#undef V_
}

int gear_eigen(int n, double *A, double *wr, double *wi, double *V)
{
    double *ort, norm;
    size_t i, nn = (size_t)n * n;
    int j, rc;
    for (i = 0; i < nn; i++)
        if (!isfinite(A[i]))
            return 1;
    ort = (double *)malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
    if (!ort)
        return -1;
    hessenberg(n, A, V, ort);
    free(ort);
    rc = schur(n, A, V, wr, wi, &norm);
    if (rc != 0)
        return rc;
    schur_vectors(n, A, V, wr, wi, norm);
    for (j = 0; j < n; j++) {   /* unit Euclidean norm, a complex pair's as one complex vector */
        const int pair = wi[j] > 0.0 && j + 1 < n;
        double big = 0.0, s = 0.0, scale;
        int k, col;
        for (col = j; col <= j + pair; col++)
            for (k = 0; k < n; k++)
                big = fmax(big, fabs(V[(size_t)k * n + col]));
        if (big == 0.0 || !isfinite(big))
            return 1;
        for (col = j; col <= j + pair; col++)
            for (k = 0; k < n; k++) {
                const double t = V[(size_t)k * n + col] / big;
                s += t * t;
            }
        scale = 1.0 / (big * sqrt(s));
        for (col = j; col <= j + pair; col++)
            for (k = 0; k < n; k++)
                V[(size_t)k * n + col] *= scale;
        j += pair;
    }
    return 0;
}

int gear_inverse(int n, const double *A, double *X)
{
    const size_t nn = (size_t)n * n;
    double *Q = (double *)malloc(sizeof(double) * (nn > 0 ? nn : 1));
    size_t i;
    if (!Q)
        return -1;
    memcpy(Q, A, sizeof(double) * nn);
    for (i = 0; i < nn; i++)
        X[i] = 0.0;
    for (i = 0; i < (size_t)n; i++)
        X[i * n + i] = 1.0;
    solve(n, Q, X);
    free(Q);
    for (i = 0; i < nn; i++)
        if (!isfinite(X[i]))
            return 1;
    return 0;
}

double gear_eigenvector_condition(int n, const double *wi, const double *V, const double *Vinv)
{
    double nv = 0.0, ni = 0.0;
    int i, j;
    for (j = 0; j < n; j++) {   /* |V|_1: a pair's two columns (v, conj v) have the same moduli */
        const int pair = wi[j] > 0.0 && j + 1 < n;
        double s = 0.0;
        for (i = 0; i < n; i++)
            s += pair ? hypot(V[(size_t)i * n + j], V[(size_t)i * n + j + 1]) : fabs(V[(size_t)i * n + j]);
        if (!(s <= nv))
            nv = s;
        j += pair;
    }
    for (j = 0; j < n; j++) {   /* |V^-1|_1: a pair's rows are (w_j -+ i w_j+1) / 2, w the rows of Vinv */
        double s = 0.0;
        for (i = 0; i < n; i++) {
            const int pair = wi[i] > 0.0 && i + 1 < n;
            if (pair) {
                s += hypot(Vinv[(size_t)i * n + j], Vinv[(size_t)(i + 1) * n + j]);
                i++;
            } else {
                s += fabs(Vinv[(size_t)i * n + j]);
            }
        }
        if (!(s <= ni))
            ni = s;
    }
    return nv * ni;
}

/* mode i of the real form (gear_eigen) as a complex eigenpair: its column j = col[i] of V and
 * whether it is a pair's first member (+1), second (-1) or real (0) */
typedef struct {
    int j, sign;
} EigenMode;

/* component r of the complex eigenvector of mode m */
static void mode_vector(int n, const double *V, EigenMode m, int r, double *re, double *im)
{
    const double *row = V + (size_t)r * n;
    *re = row[m.j];
    *im = m.sign == 0 ? 0.0 : m.sign * row[m.j + 1];
}

/* component r of the row of the complex V^-1 of mode m: (Vinv[j] -+ i Vinv[j + 1]) / 2 for a pair */
static void mode_left(int n, const double *Vinv, EigenMode m, int r, double *re, double *im)
{
    if (m.sign == 0) {
        *re = Vinv[(size_t)m.j * n + r];
        *im = 0.0;
    } else {
        *re = 0.5 * Vinv[(size_t)m.j * n + r];
        *im = -0.5 * m.sign * Vinv[(size_t)(m.j + 1) * n + r];
    }
}

int gear_eigen_refine(int n, const double *A, double *wr, double *wi, double *V, const double *Vinv)
{
    const size_t nn = (size_t)n * n;
    double *buf = (double *)malloc(sizeof(double) * (nn + 6 * (size_t)n) + sizeof(EigenMode) * (size_t)n);
    double *Vn, *rr, *ri, *er, *ei, *nwr, *nwi;
    EigenMode *mode;
    int i, j, k, r;
    if (!buf)
        return -1;
    Vn = buf; rr = Vn + nn; ri = rr + n; er = ri + n; ei = er + n; nwr = ei + n; nwi = nwr + n;
    mode = (EigenMode *)(nwi + n);
    memcpy(nwr, wr, sizeof(double) * (size_t)n);
    memcpy(nwi, wi, sizeof(double) * (size_t)n);
    for (j = 0; j < n; j++) {
        const int pair = wi[j] > 0.0 && j + 1 < n;
        mode[j].j = j;
        mode[j].sign = pair ? 1 : 0;
        if (pair) {
            mode[j + 1].j = j;
            mode[j + 1].sign = -1;
            j++;
        }
    }
    memcpy(Vn, V, sizeof(double) * nn);
    for (k = 0; k < n; k++) {
        const EigenMode mk = mode[k];
        const double a = wr[k], b = mk.sign ? wi[k] : 0.0;
        if (mk.sign < 0)
            continue;   /* a pair is refined through its first member; the second is the conjugate */
        for (r = 0; r < n; r++) {   /* R = A v - lambda v */
            const double *row = A + (size_t)r * n;
            double xr = 0.0, xi = 0.0, vr, vi;
            for (i = 0; i < n; i++) {
                mode_vector(n, V, mk, i, &vr, &vi);
                xr += row[i] * vr;
                xi += row[i] * vi;
            }
            mode_vector(n, V, mk, r, &vr, &vi);
            rr[r] = xr - (a * vr - b * vi);
            ri[r] = xi - (a * vi + b * vr);
        }
        for (i = 0; i < n; i++) {   /* E[i, k] = w_i R */
            double sr = 0.0, si = 0.0, lr, li;
            for (r = 0; r < n; r++) {
                mode_left(n, Vinv, mode[i], r, &lr, &li);
                sr += lr * rr[r] - li * ri[r];
                si += lr * ri[r] + li * rr[r];
            }
            er[i] = sr;
            ei[i] = si;
        }
        /* v += sum_i v_i E[i, k] / (lambda_k - lambda_i) over the modes i the first-order
         * perturbation describes (|E[i, k]| below 1e-3 of the gap, and the gap above
         * GEAR_EIGEN_CLUSTER of the larger eigenvalue: not a cluster of equal eigenvalues, whose
         * vectors are any basis of their space and which one step would make merely close) */
        for (i = 0; i < n; i++) {
            const EigenMode mi = mode[i];
            const double gr = a - wr[i], gi = b - (mi.sign ? mi.sign * wi[mi.j] : 0.0);
            double fr, fi;
            if (i == k || !(hypot(er[i], ei[i]) < 1e-3 * hypot(gr, gi)) ||
                !(hypot(gr, gi) > GEAR_EIGEN_CLUSTER * fmax(hypot(a, b), hypot(wr[i], mi.sign ? wi[mi.j] : 0.0))))
                continue;
            cdiv(er[i], ei[i], gr, gi, &fr, &fi);
            for (r = 0; r < n; r++) {
                double vr, vi;
                mode_vector(n, V, mi, r, &vr, &vi);
                Vn[(size_t)r * n + k] += vr * fr - vi * fi;
                if (mk.sign)
                    Vn[(size_t)r * n + k + 1] += vr * fi + vi * fr;
            }
        }
        if (isfinite(er[k]) && isfinite(ei[k]) && (!mk.sign || b + ei[k] > 0.0)) {
            nwr[k] = a + er[k];
            if (mk.sign) {
                nwr[k + 1] = nwr[k];
                nwi[k] = b + ei[k];
                nwi[k + 1] = -nwi[k];
            }
        }
    }
    memcpy(wr, nwr, sizeof(double) * (size_t)n);
    memcpy(wi, nwi, sizeof(double) * (size_t)n);
    for (j = 0; j < n; j++) {   /* unit Euclidean norm again */
        const int pair = mode[j].sign > 0;
        double big = 0.0, sum = 0.0, scale;
        int col;
        for (col = j; col <= j + pair; col++)
            for (r = 0; r < n; r++)
                big = fmax(big, fabs(Vn[(size_t)r * n + col]));
        if (!(big > 0.0 && isfinite(big))) {
            free(buf);
            return 1;
        }
        for (col = j; col <= j + pair; col++)
            for (r = 0; r < n; r++) {
                const double t = Vn[(size_t)r * n + col] / big;
                sum += t * t;
            }
        scale = 1.0 / (big * sqrt(sum));
        for (col = j; col <= j + pair; col++)
            for (r = 0; r < n; r++)
                V[(size_t)r * n + col] = Vn[(size_t)r * n + col] * scale;
        j += pair;
    }
    free(buf);
    return 0;
}
