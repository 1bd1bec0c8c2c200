/* Linear algebra of GearTransmissionNative (gear_linalg.c), the bottom layer: what the kernel and
 * the steppers compute with. Row-major matrices, plain loops, libm only.
 */
#ifndef GEAR_LINALG_H
#define GEAR_LINALG_H

/* sum_k a[k] b[k], in order */
double gear_dot(int n, const double *a, const double *b);

/* y += sum_j x[j] AT[j] for AT (cols x rows, row-major, the transpose of a rows x cols matrix):
 * every y[i] summed over j in ascending order, as gear_dot would, but vectorised */
void gear_axpy_matvec(int rows, int cols, const double *restrict AT, const double *restrict x,
                      double *restrict y);

/* E = expm(A) for the n x n row-major matrix A; 0 on success, -1 when out of memory. */
int gear_expm(int n, const double *A, double *E);

#endif
