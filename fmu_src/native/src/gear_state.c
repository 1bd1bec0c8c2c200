/* The FMU state of a GearTransmissionNative instance (see gear_instance.h): get, set, free,
 * serialise and deserialise as one self-contained byte blob; a state that does not fit this
 * instance is refused with the instance unchanged. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gear_instance.h"

#define MSG_SIZE 2048

/* ---- FMU state --------------------------------------------------------------------------------- */
/* Layout (native byte order, all fields 8 bytes): magic, version, fmi version, number of variables,
 * mode, t_free, has system, ne, start_time, t_comm, values[GEAR_NVARS], then the strings and the
 * error message (length, bytes padded to 8), then with a system: stepped, the torques of the last
 * step (3), the solver state (linear mesh: s (ne + 5), theta_r, omega_r; nonlinear mesh:
 * gear_contact_save), outputs (10). */
#define STATE_MAGIC 0x31454752414547ULL   /* "GEARGE1" */
#define STATE_VERSION 2

/* the solver state of the system as n doubles (malloc'ed): linear mesh s (ne + 5), theta_r, omega_r;
 * nonlinear mesh gear_contact_save */
static size_t solver_size(const GearSystem *g)
{
    return g->contact ? gear_contact_state_size(g->contact) : (size_t)g->N + 2;
}

static double *solver_state(const GearSystem *g, size_t *n)
{
    double *x;
    *n = solver_size(g);
    x = (double *)malloc(sizeof(double) * *n);
    if (!x)
        return NULL;
    if (g->contact) {
        gear_contact_save(g->contact, x);
    } else {
        memcpy(x, g->s, sizeof(double) * (size_t)g->N);
        x[g->N] = g->theta_r;
        x[g->N + 1] = g->omega_r;
    }
    return x;
}

/* the solver state back into the system (its size is solver_state's); 0, or -1 when invalid */
static int load_solver_state(GearSystem *g, const double *x)
{
    if (g->contact)
        return gear_contact_load(g->contact, x);
    memcpy(g->s, x, sizeof(double) * (size_t)g->N);
    g->theta_r = x[g->N];
    g->omega_r = x[g->N + 1];
    return 0;
}

typedef struct {
    unsigned char *p;
    size_t pos, size;
} Buf;

static void put(Buf *b, const void *x, size_t n)
{
    if (b->p)
        memcpy(b->p + b->pos, x, n);
    b->pos += n;
}

static void put_u64(Buf *b, uint64_t x) { put(b, &x, 8); }
static void put_f64(Buf *b, double x) { put(b, &x, 8); }

static void put_str(Buf *b, const char *s)
{
    static const char zeros[8] = {0};
    uint64_t n = s ? (uint64_t)strlen(s) + 1 : 0;
    put_u64(b, n);
    if (n) {
        put(b, s, (size_t)n);
        put(b, zeros, (size_t)((8 - n % 8) % 8));
    }
}

static void write_state(const GearInstance *inst, const double *solver, size_t n, Buf *b)
{
    int i;
    size_t k;
    const GearSystem *g = inst->sys;
    put_u64(b, STATE_MAGIC);
    put_u64(b, STATE_VERSION);
    put_u64(b, (uint64_t)inst->fmi_version);
    put_u64(b, GEAR_NVARS);
    put_u64(b, (uint64_t)inst->mode);
    put_u64(b, (uint64_t)inst->t_free);
    put_u64(b, g ? 1u : 0u);
    put_u64(b, g ? (uint64_t)g->ne : 0u);
    put_f64(b, inst->start_time);
    put_f64(b, inst->t_comm);
    for (i = 0; i < GEAR_NVARS; i++)
        put_f64(b, inst->values[i]);
    for (i = 0; i < GEAR_NVARS; i++)
        if (gear_variables[i].kind == GEAR_STRING)
            put_str(b, inst->strings[i]);
    put_str(b, inst->error);
    if (g) {
        put_u64(b, (uint64_t)g->stepped);
        for (i = 0; i < 3; i++)
            put_f64(b, g->torque[i]);
        for (k = 0; k < n; k++)
            put_f64(b, solver[k]);
        for (i = 0; i < GEAR_N_OUTPUTS; i++)
            put_f64(b, g->outputs[i]);
    }
}

GearStatus gear_state_save(GearInstance *inst, unsigned char **blob, size_t *size)
{
    Buf b = {NULL, 0, 0};
    double *solver = NULL;
    size_t n = 0;
    if (inst->sys && !(solver = solver_state(inst->sys, &n))) {
        gear_log(inst, GEAR_ERROR, "getFMUstate: out of memory");
        return GEAR_ERROR;
    }
    write_state(inst, solver, n, &b);
    b.size = b.pos;
    b.p = (unsigned char *)malloc(b.size);
    if (!b.p) {
        free(solver);
        gear_log(inst, GEAR_ERROR, "getFMUstate: out of memory");
        return GEAR_ERROR;
    }
    b.pos = 0;
    write_state(inst, solver, n, &b);
    free(solver);
    *blob = b.p;
    *size = b.size;
    return GEAR_OK;
}

typedef struct {
    const unsigned char *p;
    size_t pos, size;
    int bad;
} Reader;

static void get(Reader *r, void *x, size_t n)
{
    if (r->bad || n > r->size - r->pos) {
        r->bad = 1;
        memset(x, 0, n);
        return;
    }
    memcpy(x, r->p + r->pos, n);
    r->pos += n;
}

static uint64_t get_u64(Reader *r) { uint64_t x; get(r, &x, 8); return x; }
static double get_f64(Reader *r) { double x; get(r, &x, 8); return x; }

/* a malloc'ed copy of the next string (NULL for none); sets r->bad on malformed data */
static char *get_str(Reader *r, int *present)
{
    uint64_t n = get_u64(r);
    size_t padded;
    char *s;
    *present = n != 0;
    if (r->bad || n == 0)
        return NULL;
    padded = (size_t)(n + (8 - n % 8) % 8);
    if (n > r->size || padded > r->size - r->pos || r->p[r->pos + n - 1] != '\0') {
        r->bad = 1;
        return NULL;
    }
    s = (char *)malloc((size_t)n);
    if (!s) {
        r->bad = 1;
        return NULL;
    }
    memcpy(s, r->p + r->pos, (size_t)n);
    r->pos += padded;
    return s;
}

GearStatus gear_state_load(GearInstance *inst, const unsigned char *blob, size_t size)
{
    Reader r = {NULL, 0, 0, 0};
    double values[GEAR_NVARS], start_time, t_comm, outputs[GEAR_N_OUTPUTS], torque[3];
    char *strings[GEAR_NVARS] = {0}, *error;
    uint64_t mode, t_free, has_sys, ne, stepped = 0;
    GearSystem *target = NULL;
    GearSystem *sys = NULL;
    double *s = NULL;
    int i, present;
    const char *why = "corrupt data";
    r.p = blob;
    r.size = size;
    if (!blob || get_u64(&r) != STATE_MAGIC) {
        gear_log(inst, GEAR_ERROR, "setFMUstate: not a GearTransmissionNative FMU state; the state is unchanged");
        return GEAR_ERROR;
    }
    if (get_u64(&r) != STATE_VERSION || get_u64(&r) != (uint64_t)inst->fmi_version || get_u64(&r) != GEAR_NVARS) {
        gear_log(inst, GEAR_ERROR, "setFMUstate: the state belongs to another version of GearTransmissionNative "
                 "or to its FMI %d.0 FMU; the state is unchanged", inst->fmi_version == 2 ? 3 : 2);
        return GEAR_ERROR;
    }
    mode = get_u64(&r);
    t_free = get_u64(&r);
    has_sys = get_u64(&r);
    ne = get_u64(&r);
    start_time = get_f64(&r);
    t_comm = get_f64(&r);
    for (i = 0; i < GEAR_NVARS; i++)
        values[i] = get_f64(&r);
    for (i = 0; i < GEAR_NVARS; i++)
        if (gear_variables[i].kind == GEAR_STRING) {
            strings[i] = get_str(&r, &present);
            if (!present)
                r.bad = 1;
        }
    error = get_str(&r, &present);
    if (!r.bad && (mode > GEAR_TERMINATED || t_free > 1 || has_sys > 1 || !isfinite(start_time) || !isfinite(t_comm)))
        r.bad = 1;
    if (!r.bad && has_sys) {
        GearParameters p;
        const GearSystem *cur = inst->sys;
        int same = cur != NULL;
        gear_parameters_of(inst, values, &p);
        if (same) {
            double key[GEAR_N_STRUCT];
            gear_structure(&p, key);
            same = memcmp(key, cur->structure, sizeof key) == 0;
        }
        if (!same) {
            /* the state's parameters were valid when it was taken: rebuild the system for them */
            char problems[MSG_SIZE];
            GearInstance probe = *inst;
            memcpy(probe.values, values, sizeof values);
            memcpy(probe.strings, strings, sizeof strings);
            gear_check_values(&probe, problems, sizeof problems);
            if (problems[0]) {
                why = "its parameters are invalid";
                r.bad = 1;
            } else {
                sys = gear_system_new(&p);
                if (!sys) {
                    why = "out of memory";
                    r.bad = 1;
                }
            }
        }
        if (!r.bad && (uint64_t)(sys ? sys->ne : cur->ne) != ne) {
            why = "its system dimension does not match its parameters";
            r.bad = 1;
        }
        if (!r.bad) {
            size_t n, k;
            target = sys ? sys : inst->sys;
            stepped = get_u64(&r);
            for (i = 0; i < 3; i++)
                torque[i] = get_f64(&r);
            n = solver_size(target);
            s = (double *)malloc(sizeof(double) * n);
            if (!s) {
                why = "out of memory";
                r.bad = 1;
            } else {
                for (k = 0; k < n; k++)
                    s[k] = get_f64(&r);
                for (i = 0; i < GEAR_N_OUTPUTS; i++)
                    outputs[i] = get_f64(&r);
            }
        }
    }
    if (!r.bad && (r.pos != r.size || stepped > 1))
        r.bad = 1;
    if (!r.bad && has_sys && load_solver_state(target, s) != 0)   /* checks before it changes anything */
        r.bad = 1;
    if (r.bad) {
        gear_system_free(sys);
        free(s);
        for (i = 0; i < GEAR_NVARS; i++)
            free(strings[i]);
        free(error);
        gear_log(inst, GEAR_ERROR, "setFMUstate: the FMU state cannot be restored (%s); the state is unchanged", why);
        return GEAR_ERROR;
    }
    /* commit */
    if (has_sys) {
        if (sys) {
            gear_system_free(inst->sys);
            inst->sys = sys;
        }
        inst->sys->stepped = (int)stepped;
        memcpy(inst->sys->torque, torque, sizeof torque);
        memcpy(inst->sys->outputs, outputs, sizeof outputs);
        free(s);
    } else {
        gear_system_free(inst->sys);
        inst->sys = NULL;
    }
    memcpy(inst->values, values, sizeof values);
    for (i = 0; i < GEAR_NVARS; i++)
        if (gear_variables[i].kind == GEAR_STRING) {
            free(inst->strings[i]);
            inst->strings[i] = strings[i];
        }
    free(inst->error);
    inst->error = error;
    inst->mode = (GearMode)mode;
    inst->t_free = (int)t_free;
    inst->start_time = start_time;
    inst->t_comm = t_comm;
    inst->dirty = !has_sys && !error;
    return GEAR_OK;
}

GearStatus gear_state_get(GearInstance *inst, GearState **state)
{
    GearState *st = *state;
    unsigned char *data;
    size_t size;
    if (gear_state_save(inst, &data, &size) != GEAR_OK)
        return GEAR_ERROR;
    if (!st) {
        st = (GearState *)calloc(1, sizeof(GearState));
        if (!st) {
            free(data);
            gear_log(inst, GEAR_ERROR, "getFMUstate: out of memory");
            return GEAR_ERROR;
        }
    }
    free(st->data);
    st->data = data;
    st->size = size;
    *state = st;
    return GEAR_OK;
}

GearStatus gear_state_set(GearInstance *inst, const GearState *state)
{
    if (!state) {
        gear_log(inst, GEAR_ERROR, "setFMUstate: NULL state");
        return GEAR_ERROR;
    }
    return gear_state_load(inst, state->data, state->size);
}

void gear_state_free(GearState **state)
{
    if (*state) {
        free((*state)->data);
        free(*state);
    }
    *state = NULL;
}

GearStatus gear_state_serialize(GearInstance *inst, const GearState *state, unsigned char *buf, size_t size)
{
    if (!state || !buf) {
        gear_log(inst, GEAR_ERROR, "serializeFMUstate: NULL state or buffer");
        return GEAR_ERROR;
    }
    if (size < state->size) {
        gear_log(inst, GEAR_ERROR, "serializeFMUstate: buffer of %lu bytes, the state needs %lu",
                 (unsigned long)size, (unsigned long)state->size);
        return GEAR_ERROR;
    }
    memcpy(buf, state->data, state->size);
    return GEAR_OK;
}

GearStatus gear_state_deserialize(GearInstance *inst, const unsigned char *buf, size_t size, GearState **state)
{
    GearState *st = (GearState *)calloc(1, sizeof(GearState));
    if (st)
        st->data = (unsigned char *)malloc(size ? size : 1);
    if (!st || !st->data || (size && !buf)) {
        if (st)
            free(st->data);
        free(st);
        gear_log(inst, GEAR_ERROR, "deserializeFMUstate: %s", size && !buf ? "NULL buffer" : "out of memory");
        return GEAR_ERROR;
    }
    if (size)
        memcpy(st->data, buf, size);
    st->size = size;
    gear_state_free(state);
    *state = st;
    return GEAR_OK;
}
