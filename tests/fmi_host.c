/* A generic FMI 2.0 / 3.0 co-simulation importer driven by a script, for the FMI contract suite
 * (tests/test_fmi_contract.py): any co-simulation FMU binary, no Python in the host itself.
 *
 *   FMI_HOST_TOKEN=... FMI_HOST_RESOURCES=... fmi_host 2|3 BINARY [PRELOAD] < script
 *
 * dlopens PRELOAD first when given (RTLD_GLOBAL: the libpython a pythonfmu binary expects in its
 * process), then BINARY. FMI_HOST_TOKEN is the GUID / instantiation token, FMI_HOST_RESOURCES is
 * passed to instantiate as it is (FMI 2.0: a file: URI of the resources folder, FMI 3.0: its path
 * ending in '/'; unset: "", for an FMU that needs none). One command a line on stdin; each prints
 * one line "= COMMAND STATUS [values]" (STATUS: the FMI status 0..4; -1 for a command the host
 * refused), after a line "log STATUS CATEGORY TEXT" for every message the FMU logged in the call:
 *
 *   instantiate NAME LOGGING          instantiate (STATUS 4 when it returns NULL)
 *   enter                             FMI 2.0: setupExperiment(start 0) + enterInitializationMode
 *   exit                              exitInitializationMode
 *   set real|int|bool|string VR VALUE one value (real: strtod, so nan and inf work)
 *   get real|int|bool|string VR ...   the values after the status (reals %.17g)
 *   step H                            doStep(t, H); t advances by H when the status is OK or Warning;
 *                                     prints "terminated=0|1" (FMI 2.0: fmi2Terminated after a Discard)
 *   step_back H                       doStep(t - H, H): from a time the FMU is not at; t unchanged
 *   getstate | setstate | freestate   one FMU state slot (setstate also sets t back to the slot's time)
 *   serialize                         the slot into the byte buffer (kept across instances); prints its size
 *   deserialize [N]                   the buffer (its first N bytes) into the slot
 *   reset                             reset (t = 0)
 *   terminate | free
 *
 * Exit status 0 when the script ran to its end (whatever the FMU answered), 1 when the binary or a
 * symbol is missing, 2 for a bad command line.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define MAX_VALUES 64

static int version;
static void *lib;
static void *inst;
static double t, state_t, buffer_t;   /* the communication point; that of the state slot, of the buffer */
static void *state;
static unsigned char *buffer;
static size_t buffer_size;

typedef void (*function)(void);

static function sym(const char *name)   /* memcpy: ISO C has no cast from void * to a function */
{
    void *p = dlsym(lib, name);
    function f;
    if (!p) {
        fprintf(stderr, "fmi_host: symbol %s missing\n", name);
        exit(1);
    }
    memcpy(&f, &p, sizeof f);
    return f;
}

#define FN(type, name) ((type *)sym(name))

static void print_message(int status, const char *category, const char *text)
{
    const char *p;
    printf("log %d %s ", status, category && *category ? category : "-");
    for (p = text; *p; p++)      /* one line per message */
        putchar(*p == '\n' ? ' ' : *p);
    putchar('\n');
    fflush(stdout);
}

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...)
{
    char text[8192];
    va_list ap;
    (void)env;
    (void)name;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    print_message((int)status, category, text);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    print_message((int)status, category, message);
}

static const fmi2CallbackFunctions callbacks2 = {logger2, calloc, free, NULL, NULL};

static int instantiate(const char *name, int logging, const char *token, const char *resources)
{
    if (version == 2)
        inst = FN(fmi2InstantiateTYPE, "fmi2Instantiate")(name, fmi2CoSimulation, token, resources, &callbacks2,
                                                          fmi2False, logging ? fmi2True : fmi2False);
    else
        inst = FN(fmi3InstantiateCoSimulationTYPE, "fmi3InstantiateCoSimulation")(
            name, token, resources, fmi3False, logging ? fmi3True : fmi3False, fmi3False, fmi3False, NULL, 0, NULL,
            logger3, NULL);
    t = 0.0;
    return inst ? 0 : 4;
}

static char result[65536];   /* the "= COMMAND ..." line of the command being run */
static size_t result_length;

static void put(const char *format, ...)
{
    va_list ap;
    int n;
    va_start(ap, format);
    n = vsnprintf(result + result_length, sizeof result - result_length, format, ap);
    va_end(ap);
    if (n > 0)
        result_length = result_length + (size_t)n < sizeof result ? result_length + (size_t)n : sizeof result - 1;
}

static int set_value(const char *type, unsigned vr, const char *value)
{
    if (!strcmp(type, "real")) {
        double x = strtod(value, NULL);
        return version == 2 ? FN(fmi2SetRealTYPE, "fmi2SetReal")(inst, &vr, 1, &x)
                            : FN(fmi3SetFloat64TYPE, "fmi3SetFloat64")(inst, &vr, 1, &x, 1);
    }
    if (!strcmp(type, "int")) {
        int x = atoi(value);
        if (version == 2)
            return FN(fmi2SetIntegerTYPE, "fmi2SetInteger")(inst, &vr, 1, &x);
        {
            fmi3Int32 y = (fmi3Int32)x;
            return FN(fmi3SetInt32TYPE, "fmi3SetInt32")(inst, &vr, 1, &y, 1);
        }
    }
    if (!strcmp(type, "bool")) {
        if (version == 2) {
            fmi2Boolean x = atoi(value) ? fmi2True : fmi2False;
            return FN(fmi2SetBooleanTYPE, "fmi2SetBoolean")(inst, &vr, 1, &x);
        } else {
            fmi3Boolean x = atoi(value) ? fmi3True : fmi3False;
            return FN(fmi3SetBooleanTYPE, "fmi3SetBoolean")(inst, &vr, 1, &x, 1);
        }
    }
    if (!strcmp(type, "string"))
        return version == 2 ? FN(fmi2SetStringTYPE, "fmi2SetString")(inst, &vr, 1, &value)
                            : FN(fmi3SetStringTYPE, "fmi3SetString")(inst, &vr, 1, &value, 1);
    return -1;
}

static int get_values(const char *type, unsigned *vrs, size_t n)
{
    size_t k;
    int status;
    if (!strcmp(type, "real")) {
        double x[MAX_VALUES];
        status = version == 2 ? FN(fmi2GetRealTYPE, "fmi2GetReal")(inst, vrs, n, x)
                              : FN(fmi3GetFloat64TYPE, "fmi3GetFloat64")(inst, vrs, n, x, n);
        put("%d", status);
        for (k = 0; k < n; k++)
            put(" %.17g", x[k]);
    } else if (!strcmp(type, "int") || !strcmp(type, "bool")) {   /* both print as integers, booleans 0/1 */
        const int boolean = type[0] == 'b';
        int x[MAX_VALUES];   /* fmi2Integer and fmi2Boolean are int */
        if (version == 2) {
            status = boolean ? FN(fmi2GetBooleanTYPE, "fmi2GetBoolean")(inst, vrs, n, x)
                             : FN(fmi2GetIntegerTYPE, "fmi2GetInteger")(inst, vrs, n, x);
        } else if (boolean) {
            fmi3Boolean y[MAX_VALUES];
            status = FN(fmi3GetBooleanTYPE, "fmi3GetBoolean")(inst, vrs, n, y, n);
            for (k = 0; k < n; k++)
                x[k] = y[k];
        } else {
            fmi3Int32 y[MAX_VALUES];
            status = FN(fmi3GetInt32TYPE, "fmi3GetInt32")(inst, vrs, n, y, n);
            for (k = 0; k < n; k++)
                x[k] = (int)y[k];
        }
        put("%d", status);
        for (k = 0; k < n; k++)
            put(" %d", boolean ? x[k] != 0 : x[k]);
    } else if (!strcmp(type, "string")) {
        const char *x[MAX_VALUES];
        status = version == 2 ? FN(fmi2GetStringTYPE, "fmi2GetString")(inst, vrs, n, x)
                              : FN(fmi3GetStringTYPE, "fmi3GetString")(inst, vrs, n, x, n);
        put("%d", status);
        for (k = 0; k < n; k++)
            put(" %s", status <= 1 && x[k] ? x[k] : "?");
    } else {
        put("-1");
    }
    return 0;
}

static int do_step(double at, double h, int advance)
{
    int status, terminated = 0;
    if (version == 2) {
        status = FN(fmi2DoStepTYPE, "fmi2DoStep")(inst, at, h, fmi2True);
        if (status == fmi2Discard) {      /* what an importer asks next (fmpy does) */
            fmi2Boolean b = fmi2False;
            if (FN(fmi2GetBooleanStatusTYPE, "fmi2GetBooleanStatus")(inst, fmi2Terminated, &b) == fmi2OK)
                terminated = b ? 1 : 0;
        }
    } else {
        fmi3Boolean ev = fmi3False, term = fmi3False, early = fmi3False;
        fmi3Float64 last = 0.0;
        status = FN(fmi3DoStepTYPE, "fmi3DoStep")(inst, at, h, fmi3True, &ev, &term, &early, &last);
        terminated = term ? 1 : 0;
    }
    if (advance && status <= 1)
        t += h;
    put("%d terminated=%d", status, terminated);
    return 0;
}

static int command(char *line)
{
    char *words[MAX_VALUES + 3];
    size_t n = 0, k;
    char *p = strtok(line, " \t\r\n");
    char *rest;
    while (p && n < sizeof words / sizeof *words) {
        words[n++] = p;
        p = strtok(NULL, " \t\r\n");
    }
    if (n == 0)
        return 0;
    put("= %s ", words[0]);
    if (!strcmp(words[0], "instantiate") && n == 3) {
        const char *token = getenv("FMI_HOST_TOKEN"), *resources = getenv("FMI_HOST_RESOURCES");
        return put("%d", instantiate(words[1], atoi(words[2]), token ? token : "", resources ? resources : "")), 0;
    }
    if (!inst && strcmp(words[0], "free"))
        return put("-1 no instance"), 0;
    if (!strcmp(words[0], "enter")) {
        if (version == 2) {
            int s = FN(fmi2SetupExperimentTYPE, "fmi2SetupExperiment")(inst, fmi2False, 0.0, 0.0, fmi2False, 0.0);
            if (s > 1)
                return put("%d", s), 0;
            return put("%d", FN(fmi2EnterInitializationModeTYPE, "fmi2EnterInitializationMode")(inst)), 0;
        }
        return put("%d", FN(fmi3EnterInitializationModeTYPE, "fmi3EnterInitializationMode")(
                                inst, fmi3False, 0.0, 0.0, fmi3False, 0.0)), 0;
    }
    if (!strcmp(words[0], "exit"))
        return put("%d", version == 2 ? FN(fmi2ExitInitializationModeTYPE, "fmi2ExitInitializationMode")(inst)
                                         : FN(fmi3ExitInitializationModeTYPE, "fmi3ExitInitializationMode")(inst)), 0;
    if (!strcmp(words[0], "set") && n >= 3) {
        /* a string value is the rest of the line (it may hold spaces or be empty) */
        rest = n > 3 ? words[3] : words[2] + strlen(words[2]);
        for (k = 4; k < n; k++)
            rest[strlen(rest)] = ' ';
        return put("%d", set_value(words[1], (unsigned)strtoul(words[2], NULL, 10), rest)), 0;
    }
    if (!strcmp(words[0], "get") && n >= 3 && n - 2 <= MAX_VALUES) {
        unsigned vrs[MAX_VALUES];
        for (k = 2; k < n; k++)
            vrs[k - 2] = (unsigned)strtoul(words[k], NULL, 10);
        return get_values(words[1], vrs, n - 2);
    }
    if (!strcmp(words[0], "step") && n == 2)
        return do_step(t, strtod(words[1], NULL), 1);
    if (!strcmp(words[0], "step_back") && n == 2)
        return do_step(t - strtod(words[1], NULL), strtod(words[1], NULL), 0);
    if (!strcmp(words[0], "getstate")) {
        state_t = t;
        return put("%d", version == 2 ? FN(fmi2GetFMUstateTYPE, "fmi2GetFMUstate")(inst, &state)
                                      : FN(fmi3GetFMUStateTYPE, "fmi3GetFMUState")(inst, &state)), 0;
    }
    if (!strcmp(words[0], "setstate")) {
        int s = version == 2 ? FN(fmi2SetFMUstateTYPE, "fmi2SetFMUstate")(inst, state)
                             : FN(fmi3SetFMUStateTYPE, "fmi3SetFMUState")(inst, state);
        if (s <= 1)
            t = state_t;
        return put("%d", s), 0;
    }
    if (!strcmp(words[0], "freestate"))
        return put("%d", version == 2 ? FN(fmi2FreeFMUstateTYPE, "fmi2FreeFMUstate")(inst, &state)
                                         : FN(fmi3FreeFMUStateTYPE, "fmi3FreeFMUState")(inst, &state)), 0;
    if (!strcmp(words[0], "serialize")) {
        size_t size = 0;
        int s = version == 2 ? FN(fmi2SerializedFMUstateSizeTYPE, "fmi2SerializedFMUstateSize")(inst, state, &size)
                             : FN(fmi3SerializedFMUStateSizeTYPE, "fmi3SerializedFMUStateSize")(inst, state, &size);
        if (s > 1)
            return put("%d", s), 0;
        free(buffer);
        buffer = (unsigned char *)malloc(size ? size : 1);
        buffer_size = size;
        buffer_t = state_t;
        s = version == 2 ? FN(fmi2SerializeFMUstateTYPE, "fmi2SerializeFMUstate")(inst, state, (fmi2Byte *)buffer, size)
                         : FN(fmi3SerializeFMUStateTYPE, "fmi3SerializeFMUState")(inst, state, buffer, size);
        return put("%d %lu", s, (unsigned long)size), 0;
    }
    if (!strcmp(words[0], "deserialize")) {
        size_t size = n == 2 ? (size_t)strtoul(words[1], NULL, 10) : buffer_size;
        if (size > buffer_size)
            return put("-1 only %lu bytes", (unsigned long)buffer_size), 0;
        state_t = buffer_t;
        return put("%d", version == 2 ? FN(fmi2DeSerializeFMUstateTYPE, "fmi2DeSerializeFMUstate")(
                                               inst, (const fmi2Byte *)buffer, size, &state)
                                         : FN(fmi3DeserializeFMUStateTYPE, "fmi3DeserializeFMUState")(
                                               inst, buffer, size, &state)), 0;
    }
    if (!strcmp(words[0], "reset")) {
        t = 0.0;
        return put("%d", version == 2 ? FN(fmi2ResetTYPE, "fmi2Reset")(inst) : FN(fmi3ResetTYPE, "fmi3Reset")(inst)), 0;
    }
    if (!strcmp(words[0], "terminate"))
        return put("%d", version == 2 ? FN(fmi2TerminateTYPE, "fmi2Terminate")(inst)
                                         : FN(fmi3TerminateTYPE, "fmi3Terminate")(inst)), 0;
    if (!strcmp(words[0], "free")) {
        if (inst) {
            if (version == 2)
                FN(fmi2FreeInstanceTYPE, "fmi2FreeInstance")(inst);
            else
                FN(fmi3FreeInstanceTYPE, "fmi3FreeInstance")(inst);
        }
        inst = NULL;
        return put("0"), 0;
    }
    return put("-1 unknown command"), 0;
}

int main(int argc, char **argv)
{
    char line[4096];
    if (argc < 3 || argc > 4 || (strcmp(argv[1], "2") && strcmp(argv[1], "3"))) {
        fprintf(stderr, "usage: FMI_HOST_TOKEN=... FMI_HOST_RESOURCES=... fmi_host 2|3 BINARY [PRELOAD] < script\n");
        return 2;
    }
    version = atoi(argv[1]);
    if (argc == 4 && !dlopen(argv[3], RTLD_NOW | RTLD_GLOBAL)) {
        fprintf(stderr, "fmi_host: %s\n", dlerror());
        return 1;
    }
    lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmi_host: %s\n", dlerror());
        return 1;
    }
    while (fgets(line, sizeof line, stdin)) {
        result_length = 0;
        result[0] = '\0';
        command(line);
        printf("%s\n", result);   /* after the log messages the call produced */
        fflush(stdout);
    }
    return 0;
}
