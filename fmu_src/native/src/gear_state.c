/* The FMU state as bytes, as fracgear.fmi.state_codec (see gear_state.h): a snapshot of an instance
 * written to one self-contained blob and read back, every double bit for bit. A blob that does not
 * parse is flagged, never trusted: lengths are checked before every read. Uses libc only.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "gear_state.h"

/* Layout (native byte order, all fields 8 bytes): magic, version, fmi version, number of variables,
 * mode, t_free, has system, ne, start_time, t_comm, values[GEAR_NVARS], then the strings and the
 * error message (length, bytes padded to 8), then with a system: stepped, the torques of the last
 * step (3), the solver state (linear mesh in the modal form: z (ne: the real modes, then Re and Im of
 * each complex pair's mode), theta_r, omega_r, delta0 (2); linear mesh on the matrix-exponential
 * path: s (ne + 5), theta_r, omega_r; both then the energy account (12, gear_linear.c); nonlinear mesh:
 * y (ne + 17), the mode (6 + 3 shaft states), huge_state, the heat-flow integral, the jumps of
 * energy_stored, energy_stored(0), the work account (11, gear_contact.c)), outputs (10). */
#define STATE_MAGIC 0x31454752414547ULL   /* "GEARGE1" */
#define STATE_VERSION 5

/* ---- writing --------------------------------------------------------------------------------- */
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

static void write_state(const GearSnapshot *s, int fmi_version, Buf *b)
{
    int i;
    size_t k;
    put_u64(b, STATE_MAGIC);
    put_u64(b, STATE_VERSION);
    put_u64(b, (uint64_t)fmi_version);
    put_u64(b, GEAR_NVARS);
    put_u64(b, s->mode);
    put_u64(b, s->t_free);
    put_u64(b, s->has_system ? 1u : 0u);
    put_u64(b, s->has_system ? s->ne : 0u);
    put_f64(b, s->start_time);
    put_f64(b, s->t_comm);
    for (i = 0; i < GEAR_NVARS; i++)
        put_f64(b, s->values[i]);
    for (i = 0; i < GEAR_NVARS; i++)
        if (gear_variables[i].kind == GEAR_STRING)
            put_str(b, s->strings[i]);
    put_str(b, s->error);
    if (s->has_system) {
        put_u64(b, s->stepped);
        for (i = 0; i < 3; i++)
            put_f64(b, s->torque[i]);
        for (k = 0; k < s->n; k++)
            put_f64(b, s->solver[k]);
        for (i = 0; i < GEAR_N_OUTPUTS; i++)
            put_f64(b, s->outputs[i]);
    }
}

int gear_state_encode(const GearSnapshot *s, int fmi_version, unsigned char **blob, size_t *size)
{
    Buf b = {NULL, 0, 0};
    write_state(s, fmi_version, &b);
    b.size = b.pos;
    b.p = (unsigned char *)malloc(b.size);
    if (!b.p)
        return -1;
    b.pos = 0;
    write_state(s, fmi_version, &b);
    *blob = b.p;
    *size = b.size;
    return 0;
}

/* ---- reading --------------------------------------------------------------------------------- */
static void get(GearReader *r, void *x, size_t n)
{
    if (r->bad || n > r->size - r->pos) {
        r->bad = 1;
        memset(x, 0, n);
        return;
    }
    memcpy(x, r->p + r->pos, n);
    r->pos += n;
}

static uint64_t get_u64(GearReader *r) { uint64_t x; get(r, &x, 8); return x; }
static double get_f64(GearReader *r) { double x; get(r, &x, 8); return x; }

/* a malloc'ed copy of the next string (NULL for none); sets r->bad on malformed data */
static char *get_str(GearReader *r, int *present)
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

int gear_state_read_head(GearReader *r, const unsigned char *blob, size_t size, int fmi_version, GearSnapshot *s)
{
    int i, present;
    memset(s, 0, sizeof *s);
    r->p = blob;
    r->pos = 0;
    r->size = size;
    r->bad = 0;
    if (!blob || get_u64(r) != STATE_MAGIC)
        return GEAR_STATE_FOREIGN;
    if (get_u64(r) != STATE_VERSION || get_u64(r) != (uint64_t)fmi_version || get_u64(r) != GEAR_NVARS)
        return GEAR_STATE_OTHER;
    s->mode = get_u64(r);
    s->t_free = get_u64(r);
    s->has_system = get_u64(r);
    s->ne = get_u64(r);
    s->start_time = get_f64(r);
    s->t_comm = get_f64(r);
    for (i = 0; i < GEAR_NVARS; i++)
        s->values[i] = get_f64(r);
    for (i = 0; i < GEAR_NVARS; i++)
        if (gear_variables[i].kind == GEAR_STRING) {
            s->strings[i] = get_str(r, &present);
            if (!present)
                r->bad = 1;
        }
    s->error = get_str(r, &present);
    return 0;
}

int gear_state_read_system(GearReader *r, size_t n, GearSnapshot *s)
{
    size_t k;
    int i;
    s->stepped = get_u64(r);
    for (i = 0; i < 3; i++)
        s->torque[i] = get_f64(r);
    s->n = n;
    s->solver = (double *)malloc(sizeof(double) * n);
    if (!s->solver)
        return -1;
    for (k = 0; k < n; k++)
        s->solver[k] = get_f64(r);
    for (i = 0; i < GEAR_N_OUTPUTS; i++)
        s->outputs[i] = get_f64(r);
    return 0;
}

void gear_snapshot_free(GearSnapshot *s)
{
    int i;
    for (i = 0; i < GEAR_NVARS; i++) {
        free(s->strings[i]);
        s->strings[i] = NULL;
    }
    free(s->error);
    free(s->solver);
    s->error = NULL;
    s->solver = NULL;
}

/* ---- the FMU state object -------------------------------------------------------------------- */
void gear_state_free(GearState **state)
{
    if (*state) {
        free((*state)->data);
        free(*state);
    }
    *state = NULL;
}
