/* The shared core of the two memory steppers (gear_core.c, as fracgear.solvers.memory.MemoryCore):
 * the train's geometry, the kernels, the rigid acceleration and the initial state, which
 * gear_linear.c (the linear mesh, as MemoryStepper) and gear_contact.c (the nonlinear mesh, as
 * fracgear.solvers.contact.ContactStepper) both build on. Uses gear_kernel.c and gear_mesh.c.
 */
#ifndef GEAR_CORE_H
#define GEAR_CORE_H

#include "gear_kernel.h"
#include "gear_mesh.h"
#include "gear_parameters.h"

/* the train as both steppers see it; set by gear_core_init, then constant but for the cache of the
 * rigid acceleration */
typedef struct {
    int ne;            /* elastic state dimension 4 + n1 + n2: (delta (2), v (2), phi_1 (n1), phi_2 (n2)) */
    double r[4];       /* base radii (m) */
    double mass[3];    /* diag M */
    double Q[2][2];    /* G' M^-1 G */
    double W[3][2];    /* M^-1 G (G' M^-1 G)^-1: theta = u0 theta_r + W delta */
    double u0[3];      /* rigid mode, u0[0] = 1 */
    double m_r;        /* u0' M u0 */
    double u0_hi[2], u0_lo[2]; /* r1/r2 and r1 r3/(r2 r4) as double-doubles (the rigid acceleration) */
    double static_map[2][3];   /* F_static = S tau (1/m): gear_static_force_map */
    double teeth[2];   /* z_1, z_3: the teeth of the drivers of mesh 1, 2 */
    double f, f_tau[3];        /* rigid acceleration u0' tau / m_r of the torques f_tau */
    int f_valid;
} GearCore;

/* The core of p and its two kernels (for the highest natural frequency, at least
 * GEAR_FASTEST_FLOOR); 0, or -1 when out of memory. The kernels belong to the caller, who frees
 * them (gear_kernel_free) also on failure; kern must start empty ({0, 0, 0, NULL, NULL}). */
int gear_core_init(GearCore *g, const GearParameters *p, GearKernel kern[2]);

/* u0' tau / m_r (rad/s^2), to about one rounding of the exact u0' tau; recomputed when tau changes */
double gear_rigid_acceleration(GearCore *g, const double tau[3]);

/* Lowest and highest elastic natural angular frequencies (rad/s) of the train; not finite when the
 * parameters are numerically unusable. */
void gear_frequencies(const GearParameters *p, double w[2]);

/* The initial mesh state: base radii, G' theta0, delta0 (with the quasi-static deflection), G' omega0. */
typedef struct {
    double r[4];
    double delta_geometric[2];
    double delta0[2];
    double v0[2];
} GearInitial;

void gear_initial(const GearParameters *p, GearInitial *x);

/* Round to 9 significant digits: the key of the propagator caches of both steppers. */
double gear_step_key(double h);

#endif
