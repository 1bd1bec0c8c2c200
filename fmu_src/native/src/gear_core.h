/* The shared core of the two memory steppers (gear_core.c, as fracgear.solvers.memory.MemoryCore):
 * the train's geometry, the kernels, the rigid acceleration and the initial state, which
 * gear_linear.c (the linear mesh, as MemoryStepper) and gear_contact.c (the nonlinear mesh, as
 * fracgear.solvers.contact.ContactStepper) both build on, and the interface both implement
 * (GearStepper). Uses gear_kernel.c and gear_mesh.c.
 */
#ifndef GEAR_CORE_H
#define GEAR_CORE_H

#include <stddef.h>

#include "gear_constants.h"
#include "gear_kernel.h"
#include "gear_linalg.h"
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
    GearSimd simd;     /* the vector instructions of this machine the products use (gear_simd_detect) */
} GearCore;

/* The core of p and its two kernels (for the highest natural frequency, at least
 * GEAR_FASTEST_FLOOR); 0, or -1 when out of memory. The kernels belong to the caller, who frees
 * them (gear_kernel_free) also on failure; kern must start empty ({0, 0, 0, NULL, NULL}). */
int gear_core_init(GearCore *g, const GearParameters *p, GearKernel kern[2]);

/* u0' tau / m_r (rad/s^2), to about one rounding of the exact u0' tau; recomputed when tau changes */
double gear_rigid_acceleration(GearCore *g, const double tau[3]);

/* The work of the held torques, for energy_dissipated by the balance (MemoryCore._commit_work,
 * _work_done): runs over the runs of equal torques before the current one, which holds tau since the
 * angles theta_run; theta: the angles now (the outputs of the last accepted step). Zero-initialised:
 * no run yet. */
typedef struct {
    double runs, tau[3], theta_run[3], theta[3];
    int valid;
} GearWork;

#define GEAR_WORK_STATE 11   /* doubles of gear_work_save */

/* J from t = 0 to the angles theta */
double gear_work_done(const GearWork *w, const double theta[3]);

/* after an accepted step with tau held that ends at the angles theta: the run it belongs to (new torques
 * close the run before at the angles before the step) */
void gear_work_step(GearWork *w, const double tau[3], const double theta[3]);

void gear_work_save(const GearWork *w, double out[GEAR_WORK_STATE]);

/* 0, or -1 when not a valid work state (nothing changed) */
int gear_work_load(GearWork *w, const double in[GEAR_WORK_STATE]);

/* Lowest and highest elastic natural angular frequencies (rad/s) of the train; not finite when the
 * parameters are numerically unusable. */
void gear_frequencies(const GearParameters *p, double w[2]);

/* Whether the train has no loss: every efficiency 1, no bearing loss (GearTrain.loss_features() empty) */
int gear_lossless(const GearParameters *p);

/* A gear with an efficiency below 1 (fracgear.solvers.losses.LossyGear): it receives (1 - loss) times the
 * tooth force of its mesh while the force drives it in its direction of motion */
typedef struct {
    int mesh;      /* 0, 1 */
    int shaft;     /* its shaft (index into theta) */
    int driven;    /* the driven gear of its mesh (receives power when F omega > 0), else the driver */
    double loss;   /* 1 - efficiency */
} GearLossyGear;

/* The gears with an efficiency below 1, in the order of fracgear.solvers.losses.Losses.gears (per mesh the
 * driven gear, then the driver); their number (at most 4) */
int gear_lossy_gears(const GearParameters *p, GearLossyGear gears[4]);

/* Whether the gear receives power moving in direction (+1, -1) under a force of sign force_sign
 * (Losses.active) */
int gear_gear_active(const GearLossyGear *gear, int direction, int force_sign);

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

/* The arrays of doubles a stepper owns: *slot[k] gets n[k] zeroed doubles for k < count; 0, or -1
 * when out of memory (what was allocated is for gear_free_arrays). gear_free_arrays frees *slot[k]
 * (NULL or allocated) for k < count and sets it to NULL. */
int gear_alloc_arrays(int count, double **const slot[], const size_t n[]);
void gear_free_arrays(int count, double **const slot[]);

/* ---- the stepper interface ------------------------------------------------------------------- */
/* What both memory steppers implement, as fracgear.solvers.base.Stepper with its hooks:
 * gear_linear_new and gear_contact_new each return a stepper whose struct starts with its
 * GearStepper, the table of its functions; gear_system.c calls it through that table. */
typedef struct GearStepper GearStepper;

typedef struct {
    /* Advance by h with torques tau held (f: their rigid acceleration) and write the outputs.
     * 0: done; 1: the result would not be finite; 2: the step would need more than GEAR_MAX_PIECES
     * internal steps for a roll-indexed mesh excitation (the nonlinear mesh only); -1: out of
     * memory (all but 0: state and outputs unchanged). */
    int (*step)(GearStepper *s, const GearCore *core, double h, const double tau[3], double f,
                double outputs[GEAR_N_OUTPUTS]);
    /* the contact output of mesh i with the transmitted force F: 1 front flanks in contact, 0
     * apart (or the force limited to 0), -1 back flanks (a mesh always closed: the sign of F) */
    double (*flank)(const GearStepper *s, int i, double F);
    /* heat_flow (W), energy_dissipated (J), energy_stored (J) of the current state (Stepper.energy) */
    void (*energy)(const GearStepper *s, const GearCore *core, double out[GEAR_N_ENERGY_OUTPUTS]);
    /* the dynamic state for the FMU state: the number of doubles, and copies out of / into it
     * (load: 0, or -1 when the values are not a valid state, the stepper unchanged) */
    size_t (*state_size)(const GearStepper *s);
    void (*save)(const GearStepper *s, double *out);
    int (*load)(GearStepper *s, const double *in);
    void (*destroy)(GearStepper *s);
} GearStepperOps;

struct GearStepper {
    const GearStepperOps *ops;
};

#endif
