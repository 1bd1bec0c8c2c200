/* GearTransmissionNative: the memory solver of fracgear in C99 (libc + libm only).
 *
 * The model part of the native FMU, independent of the FMI version:
 *   gear_kernel.c  sum-of-exponentials kernel of the Caputo derivative (fracgear.kernels.soe_kernel)
 *   gear_expm.c    matrix exponential (scaling and squaring with Pade approximants)
 *   gear_model.c   the gear train, the assembled elastic system, the exact step, the state
 * The FMI 2.0 and FMI 3.0 function layers (fmi2Functions.c, fmi3Functions.c) sit on top of the
 * FMI-independent instance behaviour in gear_instance.c. No global state: every instance owns its
 * memory, so instances are independent and may run in parallel threads.
 *
 * The method is the one of /tmp/coord/memory_formulation.md as implemented by
 * fracgear.steppers.MemoryStepper (docs/fmu.md, section "The native FMU").
 */
#ifndef GEAR_MODEL_H
#define GEAR_MODEL_H

#include <stddef.h>

/* ---- kernel (gear_kernel.c) ------------------------------------------------------------------- */
#define GEAR_RADAU_NODES 3
#define GEAR_ALPHA_EDGE_0 1e-100 /* alpha below this: the alpha = 0 kernel (a spring on delta - delta(0)) */
#define GEAR_ALPHA_EDGE_1 2e-9   /* 1 - alpha below this: the alpha = 1 kernel (a dashpot) */
#define GEAR_HORIZON 1e4         /* s: longest time for which the slow part is exact */
/* rad/s: the kernel is built for the highest natural frequency but at least this one, so it is
 * right for responses down to ~1/(27 GEAR_FASTEST_FLOOR) s, i.e. steps of 1 us and more (a load
 * step is answered at t = h, 2h, ..., where a slow train still sees D^alpha at ~1/h) */
#define GEAR_FASTEST_FLOOR 1e5

/* D^alpha delta ~ spring (delta - delta(0)) + dashpot delta' + sum_j weights[j] phi_j,
 * phi_j' = -rates[j] phi_j + delta', phi_j(0) = 0, all rates > 0, all weights > 0. */
typedef struct {
    double spring;
    double dashpot;
    int n;
    double *rates;
    double *weights;
} GearKernel;

/* 0 on success, -1 when out of memory. fastest: highest angular frequency (rad/s) to represent. */
int gear_kernel_build(GearKernel *k, double alpha, double tolerance, double fastest, double horizon);
void gear_kernel_free(GearKernel *k);

/* ---- matrix exponential (gear_expm.c) ----------------------------------------------------------- */
/* E = expm(A) for the n x n row-major matrix A; 0 on success, -1 when out of memory. */
int gear_expm(int n, const double *A, double *E);

/* ---- gear train and memory solver (gear_model.c) ------------------------------------------------ */
#define GEAR_N_OUTPUTS 10   /* theta (3), omega (3), delta (2), F (2) */
#define GEAR_N_STRUCT 18    /* the 17 gear parameters and the tolerance: what the system depends on */
#define GEAR_CACHE_SIZE 8        /* expm-derived maps kept per instance, per 9-digit key (LRU) */
#define GEAR_STEP_CACHE_SIZE 16  /* step propagators kept per instance, per exact step size (LRU) */

typedef struct {
    double J[4];
    double z[4];
    double m_12, m_34, pressure_angle;
    double c[2], alpha[2], c_alpha[2];
    double tolerance;
    double theta0[3], omega0[3];
    int quasi_static;
    double tau0[3];   /* the torques at initialisation (quasi-static start) */
} GearParameters;

typedef struct {
    double key;       /* step size the maps were computed for (h rounded to 9 digits); 0: empty */
    unsigned long used;
    double *PT;       /* P(key)^T, N x ne row-major: column j of P contiguous (vectorised axpy) */
    double *dPT;      /* (dP/dh)(key)^T, N x ne */
} GearMap;

typedef struct {
    double h;         /* the exact step size; 0: empty */
    unsigned long used;
    double *PT;       /* (P(key) + (h - key) dP/dh(key))^T, N x ne */
} GearStepMap;

typedef struct {
    double structure[GEAR_N_STRUCT]; /* gear parameters + tolerance this system was built for */
    int ne;            /* elastic state dimension 4 + n1 + n2 */
    int N;             /* augmented dimension ne + 5: (e, tau (3), delta0 (2)) */
    double r[4];       /* base radii (m) */
    double u0[3];      /* rigid mode, u0[0] = 1 */
    double m_r;        /* u0' M u0 */
    double u0_hi[2], u0_lo[2]; /* r1/r2 and r1 r3/(r2 r4) as double-doubles (the rigid acceleration) */
    double f, f_tau[3];        /* rigid acceleration u0' tau / m_r of the torques f_tau */
    int f_valid;
    double W[3][2];    /* M^-1 G (G' M^-1 G)^-1 */
    double *aug;       /* N x N row-major */
    double *fcoef;     /* 2 x N: F_i = fcoef_i . s */
    GearMap cache[GEAR_CACHE_SIZE];
    GearStepMap steps[GEAR_STEP_CACHE_SIZE];
    GearStepMap *last; /* the propagator of the previous step (no lookup while h repeats) */
    unsigned long clock;
    double *work;      /* N: scratch for the next state */
    /* the dynamic state */
    double *s;         /* N: (e, tau, delta0) */
    double theta_r, omega_r;
    double outputs[GEAR_N_OUTPUTS];
} GearSystem;

/* Build the system at its initial state; NULL when out of memory. The parameters must be valid. */
GearSystem *gear_system_new(const GearParameters *p);
void gear_system_free(GearSystem *g);

/* Advance by h with torques tau held. 0: done; 1: the result would not be finite (state unchanged);
 * -1: out of memory (state unchanged). h must be finite and > 0, tau finite. */
int gear_system_step(GearSystem *g, double h, const double tau[3]);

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

/* The values the system (kernel, propagators) depends on: equal keys, same system. */
void gear_structure(const GearParameters *p, double key[GEAR_N_STRUCT]);

/* Round to 9 significant digits (the propagator key). */
double gear_step_key(double h);

#endif
