/* The memory solver of the nonlinear mesh (gear_contact.c, as fracgear.solvers.contact.ContactStepper):
 * backlash with contact loss and a force limit, a stiffness wave and a static transmission error,
 * with the mesh events located inside each step. Uses gear_linalg.c, gear_mesh.c and gear_core.c;
 * gear_system.c chooses it for a nonlinear mesh.
 */
#ifndef GEAR_CONTACT_H
#define GEAR_CONTACT_H

#include <stddef.h>

#include "gear_constants.h"
#include "gear_core.h"

typedef struct GearContact GearContact;

/* The stepper at the initial state of p, from the kernels of the core; NULL when out of memory.
 * Writes the outputs at t = 0 (the relaxed element). */
GearContact *gear_contact_new(const GearCore *core, const GearParameters *p, const GearKernel kern[2],
                              double outputs[GEAR_N_OUTPUTS]);
void gear_contact_free(GearContact *c);

/* Advance by h with torques tau held (f: their rigid acceleration) and write the outputs. 0: done;
 * 1: the result would not be finite; 2: the step would need more than GEAR_MAX_PIECES internal
 * steps for a roll-indexed mesh excitation; -1: out of memory (all but 0: state and outputs
 * unchanged). */
int gear_contact_step(GearContact *c, const GearCore *core, double h, const double tau[3], double f,
                      double outputs[GEAR_N_OUTPUTS]);

/* the contact output of mesh i with the transmitted force F: 1 front flanks in contact, 0 apart
 * (or the force limited to 0), -1 back flanks (without backlash the sign of F) */
double gear_contact_flank(const GearContact *c, int i, double F);

/* the dynamic state for the FMU state: the number of doubles, and copies out of / into it
 * (gear_contact_load: 0, or -1 when the values are not a valid state, c unchanged) */
size_t gear_contact_state_size(const GearContact *c);
void gear_contact_save(const GearContact *c, double *out);
int gear_contact_load(GearContact *c, const double *in);

#endif
