/* The FMU state as bytes (gear_state.c, as fracgear.fmi.state_codec): an instance's snapshot
 * written to and read from one self-contained blob. It knows the layout, not what the values mean:
 * gear_instance.c takes the snapshots and checks and restores them. Uses libc only.
 */
#ifndef GEAR_STATE_H
#define GEAR_STATE_H

#include <stddef.h>
#include <stdint.h>

#include "gear_constants.h"
#include "gear_variables.h"

/* An instance's FMU state as data. Read from a blob it owns its strings, error and solver state
 * (gear_snapshot_free); to write one, the instance lends them. */
typedef struct {
    uint64_t mode, t_free;
    double start_time, t_comm;
    double values[GEAR_NVARS];   /* reals, integers and booleans */
    char *strings[GEAR_NVARS];   /* the values of the string variables (NULL for other kinds) */
    char *error;                 /* why the parameters are invalid, or NULL */
    uint64_t has_system, ne;     /* with a system (ne: its elastic state dimension): */
    uint64_t stepped;            /*   a step was made, with the torques */
    double torque[3];
    size_t n;                    /*   the stepper's dynamic state, n doubles (gear_system_save) */
    double *solver;
    double outputs[GEAR_N_OUTPUTS];
} GearSnapshot;

/* the blob of snapshot s of an FMI fmi_version.0 instance (malloc'ed) and its size; 0, or -1 when
 * out of memory */
int gear_state_encode(const GearSnapshot *s, int fmi_version, unsigned char **blob, size_t *size);

/* Reading a blob: the head (everything up to the system part), then, once the instance knows the
 * size n of its stepper's state, the system part. A truncated or malformed blob sets bad. */
typedef struct {
    const unsigned char *p;
    size_t pos, size;
    int bad;
} GearReader;

#define GEAR_STATE_FOREIGN 1   /* not a GearTransmissionNative FMU state */
#define GEAR_STATE_OTHER 2     /* of another version, another variable table or the other FMI version */
/* 0 (s filled as far as read; r->bad: corrupt), GEAR_STATE_FOREIGN or GEAR_STATE_OTHER */
int gear_state_read_head(GearReader *r, const unsigned char *blob, size_t size, int fmi_version, GearSnapshot *s);
/* stepped, the torques, the n doubles of the stepper's state and the outputs; 0, or -1 when out of
 * memory */
int gear_state_read_system(GearReader *r, size_t n, GearSnapshot *s);
/* the strings, error and solver state of a snapshot read from a blob */
void gear_snapshot_free(GearSnapshot *s);

/* The FMU state object of both FMI layers (fmi2FMUstate / fmi3FMUState point to one): a blob. */
typedef struct {
    unsigned char *data;
    size_t size;
} GearState;

void gear_state_free(GearState **state);

#endif
