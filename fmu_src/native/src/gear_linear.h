/* The memory solver of the linear mesh (gear_linear.c, as fracgear.solvers.memory.MemoryStepper):
 * the always-closed mesh of constant stiffness, advanced exactly by one matrix-vector product per
 * step. Uses gear_linalg.c and gear_core.c; gear_system.c chooses it for a linear mesh.
 */
#ifndef GEAR_LINEAR_H
#define GEAR_LINEAR_H

#include <stddef.h>

#include "gear_constants.h"
#include "gear_core.h"

typedef struct GearLinear GearLinear;

/* The stepper at the initial state of p, from the kernels of the core; NULL when out of memory.
 * Writes the outputs at t = 0 (the relaxed element). */
GearLinear *gear_linear_new(const GearCore *core, const GearParameters *p, const GearKernel kern[2],
                            double outputs[GEAR_N_OUTPUTS]);
void gear_linear_free(GearLinear *g);

/* Advance by h with torques tau held (f: their rigid acceleration) and write the outputs. 0: done;
 * 1: the result would not be finite; -1: out of memory (both: state and outputs unchanged). */
int gear_linear_step(GearLinear *g, const GearCore *core, double h, const double tau[3], double f,
                     double outputs[GEAR_N_OUTPUTS]);

/* the dynamic state for the FMU state: the number of doubles, and copies out of / into it */
size_t gear_linear_state_size(const GearLinear *g);
void gear_linear_save(const GearLinear *g, double *out);
void gear_linear_load(GearLinear *g, const double *in);

#endif
