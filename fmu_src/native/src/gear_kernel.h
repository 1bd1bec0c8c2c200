/* The sum-of-exponentials kernel of the Caputo derivative (gear_kernel.c, as
 * fracgear.solvers.kernels.soe_kernel); uses gear_linalg.c.
 */
#ifndef GEAR_KERNEL_H
#define GEAR_KERNEL_H

/* D^alpha delta ~ spring (delta - delta(0)) + dashpot delta' + sum_j weights[j] phi_j,
 * phi_j' = -rates[j] phi_j + delta', phi_j(0) = 0, all rates > 0, all weights > 0. */
typedef struct {
    double spring;
    double dashpot;
    int n;
    double *rates;
    double *weights;
} GearKernel;

/* 0 on success, -1 when out of memory. fastest: highest angular frequency (rad/s) to represent;
 * horizon: longest time (s) for which the slow part is exact (GEAR_HORIZON). */
int gear_kernel_build(GearKernel *k, double alpha, double tolerance, double fastest, double horizon);
void gear_kernel_free(GearKernel *k);

/* whether the element c_alpha D^alpha of kernel k dissipates (a dashpot or a relaxing branch with
 * c_alpha > 0; solvers.energy.dissipates) */
int gear_kernel_dissipates(const GearKernel *k, double c_alpha);

#endif
