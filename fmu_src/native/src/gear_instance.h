/* FMI-independent behaviour of a GearTransmissionNative instance: variable values, modes,
 * parameter validation, initialisation, the communication step, the FMU state. The FMI 2.0 and
 * FMI 3.0 layers (fmi2Functions.c, fmi3Functions.c) only translate types, value references and
 * status codes. Variables are addressed by their index in the generated table (gear_variables.h).
 */
#ifndef GEAR_INSTANCE_H
#define GEAR_INSTANCE_H

#include <stddef.h>

#include "gear_model.h"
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

GearStatus gear_do_step(GearInstance *inst, double current_time, double step_size);

/* shared by gear_instance.c and gear_state.c: the model parameters of a value table, and the
 * messages of every invalid value ("" when all are valid) */
void gear_parameters_of(const GearInstance *inst, const double *values, GearParameters *p);
void gear_check_values(const GearInstance *inst, char *problems, size_t size);

/* FMU state as a self-contained byte blob (also the serialised form; gear_state.c) */
GearStatus gear_state_save(GearInstance *inst, unsigned char **blob, size_t *size);
GearStatus gear_state_load(GearInstance *inst, const unsigned char *blob, size_t size);

/* The FMU state object of both FMI layers (fmi2FMUstate / fmi3FMUState point to one): get fills
 * *state (a new one when *state is NULL), set restores it, the others as FMI defines them. */
typedef struct {
    unsigned char *data;
    size_t size;
} GearState;

GearStatus gear_state_get(GearInstance *inst, GearState **state);
GearStatus gear_state_set(GearInstance *inst, const GearState *state);
void gear_state_free(GearState **state);
GearStatus gear_state_serialize(GearInstance *inst, const GearState *state, unsigned char *buf, size_t size);
GearStatus gear_state_deserialize(GearInstance *inst, const unsigned char *buf, size_t size, GearState **state);

#endif
