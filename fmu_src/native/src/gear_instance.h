/* FMI-independent behaviour of a GearTransmissionNative instance (gear_instance.c, as
 * fracgear.fmi.slave): variable values, modes, parameter validation, initialisation, the
 * communication step, taking and restoring the FMU state. Uses gear_system.c, gear_core.c and
 * gear_state.c. The FMI 2.0 and FMI 3.0 layers (fmi2Functions.c, fmi3Functions.c) sit on top and
 * only translate types, value references and status codes. Variables are addressed by their index
 * in the generated table (gear_variables.h).
 */
#ifndef GEAR_INSTANCE_H
#define GEAR_INSTANCE_H

#include <stddef.h>

#include "gear_state.h"
#include "gear_system.h"
#include "gear_variables.h"

typedef enum { GEAR_OK = 0, GEAR_WARNING = 1, GEAR_DISCARD = 2, GEAR_ERROR = 3, GEAR_FATAL = 4 } GearStatus;
typedef enum { GEAR_INSTANTIATED, GEAR_INITIALIZATION, GEAR_STEPPING, GEAR_TERMINATED } GearMode;

/* message sink of the FMI layer; category is one of the modelDescription's LogCategories */
typedef void (*GearLogFn)(void *env, GearStatus status, const char *category, const char *message);

typedef struct {
    char *name;
    void *env;
    GearLogFn log;
    int logging_on;
    int fmi_version;                    /* 2 or 3: an FMU state belongs to one of them */
    GearMode mode;
    double values[GEAR_NVARS];          /* reals, integers and booleans */
    char *strings[GEAR_NVARS];          /* string values (NULL for other kinds) */
    GearSystem *sys;                    /* NULL until a valid initialisation */
    int dirty;                          /* a value the system depends on changed since it was built */
    char *error;                        /* why the parameters are invalid, or NULL */
    double start_time, t_comm;
    int t_free;                         /* the first doStep after initialisation may start anywhere */
} GearInstance;

GearInstance *gear_instance_new(const char *name, int fmi_version, void *env, GearLogFn log, int logging_on);
void gear_instance_free(GearInstance *inst);
void gear_instance_reset(GearInstance *inst);

void gear_log(GearInstance *inst, GearStatus status, const char *fmt, ...);

GearStatus gear_enter_initialization(GearInstance *inst, double start_time);
GearStatus gear_exit_initialization(GearInstance *inst);
GearStatus gear_terminate(GearInstance *inst);

/* typed access by table index; kind must be the variable's kind */
GearStatus gear_get_number(GearInstance *inst, int index, GearKind kind, double *value);
GearStatus gear_set_number(GearInstance *inst, int index, GearKind kind, double value);
GearStatus gear_get_string(GearInstance *inst, int index, const char **value);
GearStatus gear_set_string(GearInstance *inst, int index, const char *value);

/* Error (with a message, the instance unchanged) for a step it cannot take; see gear_instance.c */
GearStatus gear_do_step(GearInstance *inst, double current_time, double step_size);

/* The FMU state (GearState, gear_state.h; its blob is also the serialised form), the six calls
 * both FMI layers wrap: get fills *state (a new one when *state is NULL), set restores it (a state
 * that does not fit is refused, the instance unchanged), free frees *state and sets it to NULL, the
 * others as FMI defines them. A NULL where FMI passes an object or a place for one is refused
 * (GEAR_ERROR). */
GearStatus gear_get_fmu_state(GearInstance *inst, GearState **state);
GearStatus gear_set_fmu_state(GearInstance *inst, const GearState *state);
GearStatus gear_free_fmu_state(GearInstance *inst, GearState **state);
GearStatus gear_serialized_fmu_state_size(GearInstance *inst, const GearState *state, size_t *size);
GearStatus gear_serialize_fmu_state(GearInstance *inst, const GearState *state, unsigned char *buf, size_t size);
GearStatus gear_deserialize_fmu_state(GearInstance *inst, const unsigned char *buf, size_t size,
                                      GearState **state);

#endif
