/* GearTransmissionNative: the memory solver of fracgear in C99 (libc + libm only).
 *
 * The model part of the native FMU, independent of the FMI version:
 *   gear_kernel.c  sum-of-exponentials kernel of the Caputo derivative (fracgear.solvers.kernels.soe_kernel)
 *   gear_expm.c    matrix exponential (scaling and squaring with Pade approximants)
 *   gear_model.c   the gear train, the assembled elastic system, the exact step, the state
 *   gear_contact.c the nonlinear mesh (backlash, stiffness wave, transmission error): the memory
 *                  solver with mesh events (fracgear.solvers.contact.ContactStepper) and the mesh outputs
 * The FMI 2.0 and FMI 3.0 function layers (fmi2Functions.c, fmi3Functions.c) sit on top of the
 * FMI-independent instance behaviour in gear_instance.c. No global state: every instance owns its
 * memory, so instances are independent and may run in parallel threads.
 *
 * The method is the one of /tmp/coord/memory_formulation.md as implemented by
 * fracgear.solvers.memory.MemoryStepper (docs/fmu.md, section "The native FMU").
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

/* sum_k a[k] b[k], in order */
double gear_dot(int n, const double *a, const double *b);
/* y += sum_j x[j] AT[j] for AT (cols x rows, row-major, the transpose of a rows x cols matrix):
 * every y[i] summed over j in ascending order, as gear_dot would, but vectorised (gear_model.c) */
void gear_axpy_matvec(int rows, int cols, const double *restrict AT, const double *restrict x,
                      double *restrict y);

/* ---- matrix exponential (gear_expm.c) ----------------------------------------------------------- */
/* E = expm(A) for the n x n row-major matrix A; 0 on success, -1 when out of memory. */
int gear_expm(int n, const double *A, double *E);

/* ---- gear train and memory solver (gear_model.c) ------------------------------------------------ */
#define GEAR_N_OUTPUTS 10   /* theta (3), omega (3), delta (2), F (2) */
#define GEAR_N_MESH_OUTPUTS 6 /* contact (2), mesh frequency (2), dynamic factor (2) */
/* what the system depends on: the 17 gear parameters, the tolerance, the 14 mesh parameters, the
 * event tolerance and the steps per mesh cycle */
#define GEAR_N_STRUCT 34
#define GEAR_CACHE_SIZE 8        /* expm-derived maps kept per instance, per 9-digit key (LRU) */
#define GEAR_STEP_CACHE_SIZE 16  /* step propagators kept per instance, per exact step size (LRU) */

typedef struct {
    double J[4];
    double z[4];
    double m_12, m_34, pressure_angle;
    double c[2], alpha[2], c_alpha[2];
    double tolerance;
    /* the mesh nonlinearity per mesh (fracgear.model.train.MESH_PARAMETERS) and its solver settings */
    double contact_ratio[2], stiffness_ratio[2], mesh_phase[2], backlash[2];
    double ste[2][3];  /* amplitudes of the harmonics 1..3 of the static transmission error (m) */
    double event_tolerance;
    int steps_per_mesh_cycle;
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

struct GearContact;   /* the nonlinear mesh's solver (gear_contact.c) */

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
    double mass[3];    /* diag M */
    double static_map[2][3]; /* F_static = S tau (1/m): pinv(G) (I - M u0 u0' / m_r) */
    double teeth[2];   /* z_1, z_3: the teeth of the drivers of mesh 1, 2 */
    struct GearContact *contact; /* NULL: the linear mesh (this file's exact step) */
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
    int stepped;       /* a step was made: torque holds its torques (the dynamic factor) */
    double torque[3];
} GearSystem;

/* Build the system at its initial state; NULL when out of memory. The parameters must be valid. */
GearSystem *gear_system_new(const GearParameters *p);
void gear_system_free(GearSystem *g);

/* Advance by h with torques tau held. 0: done; 1: the result would not be finite (state unchanged);
 * 2: the step would need more than GEAR_MAX_PIECES internal steps for a roll-indexed mesh excitation
 * (state unchanged); -1: out of memory (state unchanged). h must be finite and > 0, tau finite. */
#define GEAR_MAX_PIECES 65536   /* internal steps per communication step (ContactStepper.MAX_PIECES) */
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

/* ---- the nonlinear mesh (gear_contact.c) -------------------------------------------------------- */
/* Stiffness wave and transmission error of one mesh, functions of its roll position x (cycles):
 * fracgear.model.mesh.MeshExcitation. */
typedef struct {
    int shaft;          /* driving shaft (index into theta) */
    double teeth;       /* teeth of the driving gear */
    double phase;       /* x at zero driver angle */
    double dbl;         /* fraction of a cycle with two pairs in contact; 0: constant stiffness */
    double factors[2];  /* stiffness factor with one pair, with two pairs */
    double ste[3];      /* A_1, A_2, A_3 (m) */
} GearExcitation;

void gear_excitations(const GearParameters *p, GearExcitation ex[2]);
double gear_position(const GearExcitation *m, double theta_driver);
int gear_level(const GearExcitation *m, double x);
double gear_error(const GearExcitation *m, double x);

/* 1 when every mesh parameter keeps the seed's linear constant mesh (fracgear's is_linear_mesh) */
int gear_mesh_is_linear(const GearParameters *p);

/* Build the nonlinear solver into g (whose geometry is set) from the kernels: 0, or -1 when out of
 * memory. It sets g's initial outputs (the relaxed element at t = 0). */
int gear_contact_new(GearSystem *g, const GearParameters *p, const GearKernel kern[2]);
void gear_contact_free(struct GearContact *c);
/* Advance by h with torques tau (rigid acceleration f): as gear_system_step. */
int gear_contact_step(GearSystem *g, double h, const double tau[3], double f);

/* the dynamic state of the nonlinear solver for the FMU state: the number of doubles, and copies
 * out of / into it (gear_contact_load: 0, or -1 when the values are not a valid state) */
size_t gear_contact_state_size(const struct GearContact *c);
void gear_contact_save(const struct GearContact *c, double *out);
int gear_contact_load(struct GearContact *c, const double *in);

/* contact_1, contact_2, mesh_frequency_1, _2, dynamic_factor_1, _2 (fracgear's Stepper.mesh_outputs):
 * the dynamic factor refers to the torques of the last step, before the first step to tau_now */
void gear_mesh_outputs(const GearSystem *g, const double tau_now[3], double out[GEAR_N_MESH_OUTPUTS]);

#endif
