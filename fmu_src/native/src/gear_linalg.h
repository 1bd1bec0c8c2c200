/* Linear algebra of GearTransmissionNative (gear_linalg.c), the bottom layer: what the kernel and
 * the steppers compute with. Row-major matrices, plain loops, libm only.
 */
#ifndef GEAR_LINALG_H
#define GEAR_LINALG_H

/* sum_k a[k] b[k], in order */
double gear_dot(int n, const double *a, const double *b);

/* The vector instructions the products may use: AVX2 where the CPU and the OS have it (x86-64), else
 * those of the build's baseline. Detected once per instance (gear_simd_detect), passed to the products. */
typedef enum { GEAR_SIMD_BASELINE = 0, GEAR_SIMD_AVX2 = 1 } GearSimd;

GearSimd gear_simd_detect(void);

/* y += sum_j x[j] AT[j] for AT (cols x rows, row-major, the transpose of a rows x cols matrix):
 * every y[i] summed over j in ascending order, as gear_dot would, but vectorised (the same result
 * for every `simd`) */
void gear_axpy_matvec(GearSimd simd, int rows, int cols, const double *restrict AT, const double *restrict x,
                      double *restrict y);

/* E = expm(A) for the n x n row-major matrix A; 0 on success, -1 when out of memory. */
int gear_expm(int n, const double *A, double *E);

/* Balancing by a diagonal similarity of powers of 2, as LAPACK's dgebal with job 'S' (scaling, no
 * permutation; the row and column 2-norms, factor 0.95): A (n x n, row-major) becomes D^-1 A D in
 * place, d the diagonal of D. 0, or -1 for non-finite entries. */
int gear_balance_scaling(int n, double *A, double *d);

/* The eigenvalues wr + i wi and eigenvectors of the real n x n row-major matrix A (destroyed): the
 * Hessenberg form by Householder similarities, the Schur form by the Francis double-shift QR
 * iteration, the eigenvectors by back substitution on it (EISPACK orthes and hqr2, as the public
 * domain JAMA has them), no balancing (gear_balance_scaling does that). V (n x n, row-major) holds
 * them in real form: column j is the eigenvector of a real wr[j] (wi[j] == 0); a complex pair has
 * wi[j] > 0, wi[j + 1] = -wi[j], and columns j, j + 1 the real and imaginary parts of the
 * eigenvector of wr[j] + i wi[j] (its conjugate's is their conjugate). Every eigenvector has unit
 * Euclidean norm (as numpy.linalg.eig's). 0; 1 for non-finite entries or no convergence (30 n QR
 * iterations in all); -1 when out of memory. */
int gear_eigen(int n, double *A, double *wr, double *wi, double *V);

/* One Newton step on the eigendecomposition of gear_eigen (wr, wi, V in its real form) with Vinv the
 * inverse of V: with E = V^-1 (A V - V Lambda) (complex, from the real forms), every eigenvalue
 * becomes lambda_k + E_kk and every eigenvector v_k + sum_i v_i E_ik / (lambda_k - lambda_i), over
 * the modes i whose E_ik is below 1e-3 of the gap (a cluster of equal eigenvalues keeps its basis),
 * normalised again. The QR iteration leaves errors of ~eps |A| in every eigenvalue and eigenvector
 * component, large for the slow modes of a graded matrix; after the step they are ~eps |w| |A| |v|.
 * A pair stays a pair. V^-1 is the caller's to form again. 0; 1 when a vector is not finite; -1
 * when out of memory (on failure V may be partly changed). */
int gear_eigen_refine(int n, const double *A, double *wr, double *wi, double *V, const double *Vinv);

/* X = A^-1 (n x n, row-major) by LU with partial pivoting; 0, 1 when the result is not finite (A
 * singular), -1 when out of memory */
int gear_inverse(int n, const double *A, double *X);

/* The 1-norm condition number |V|_1 |V^-1|_1 of the complex eigenvector matrix whose real form
 * gear_eigen gives (V, wi), from the real form's inverse Vinv */
double gear_eigenvector_condition(int n, const double *wi, const double *V, const double *Vinv);

#endif
