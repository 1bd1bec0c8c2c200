/* A minimal FMI co-simulation importer for the tests and the benchmark (no Python in its process).
 *
 *   native_host run   2|3 BINARY TOKEN N DT VR_TAU0 VR_OUT0 TAU_IN TAU_MID TAU_OUT [VR=VALUE ...]
 *   native_host state 2|3 BINARY TOKEN N DT VR_TAU0 VR_OUT0 TAU_IN TAU_MID TAU_OUT [VR=VALUE ...]
 *   native_host bench 2|3 BINARY TOKEN N DT VR_TAU0 VR_OUT0 TAU_IN TAU_MID TAU_OUT [VR=VALUE ...]
 *   native_host benchh 2|3 BINARY TOKEN N DT VR_TAU0 VR_OUT0 TAU_IN TAU_MID TAU_OUT [VR=VALUE ...]
 *   native_host threads 2|3 BINARY TOKEN N DT VR_TAU0 VR_OUT0 TAU_IN TAU_MID TAU_OUT [VR=VALUE ...]
 *
 * dlopens BINARY, instantiates it (FMI 2.0 or 3.0 co-simulation), sets the Real/Float64 parameters
 * VR=VALUE, initialises and makes N communication steps as fmpy's simulate_fmu does: t_k = k DT,
 * step t_{k+1} - t_k, the torques (value references VR_TAU0 .. VR_TAU0 + 2) set before every step.
 * run:   prints t and the 10 outputs (value references VR_OUT0 ..) after every step, %.17g.
 * state: after N/2 steps serialises the FMU state, steps on to N, frees the instance, offers a fresh
 *        instance corrupt copies of the state (truncated, bytes flipped), restores the real one and
 *        replays; prints "identical" when the replay is bit for bit.
 * bench: prints the mean wall time (ns) of one set + doStep + get (torques in, 10 outputs out), the
 *        torques changing every step, the step size DT throughout.
 * benchh: as bench with a new step size every step, h_k = DT (1 + 1e-7 (k mod 1000)): every step
 *        another 9-digit key (the matrix-exponential path computes one expm per step).
 * threads: four instances (torques scaled by 1, 2, 3, 4) run N steps in four threads at once, then
 *        the same four runs one after the other; prints "identical" when every output matches.
 * Exit status 0 on success; FMI errors print the failing call and exit 1. The resource location
 * passed to instantiate is $FMU_RESOURCES (a file: URI; "" when unset: the native FMU needs none).
 *
 *   native_host eigen < MATRIX
 *
 * Only when compiled with -DNATIVE_HOST_LINALG and the FMU's sources/gear_linalg.c (the model layer
 * on its own, no FMU): reads n and the n x n matrix A (row by row, whitespace separated) from stdin,
 * balances it (gear_balance_scaling), decomposes the balanced matrix Ab as gear_linear.c does
 * (gear_eigen, gear_inverse, twice gear_eigen_refine and gear_inverse) and prints, %.17g, the line
 * "d" and the n scaling factors, the lines "wr" and "wi" with the eigenvalues, the line "cond" with
 * the 1-norm condition number of the eigenvectors, then n lines of V (the real form of gear_eigen)
 * and n lines of Ab. Exit status 1 when gear_eigen fails.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef _WIN32   /* the Windows build (run under wine) offers run and state only */
#include <windows.h>
#define dlopen(path, flags) ((void *)LoadLibraryA(path))
#define dlsym(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#define dlclose(lib) FreeLibrary((HMODULE)(lib))
#define dlerror() "LoadLibrary failed"
#else
#include <dlfcn.h>
#include <pthread.h>
#endif

#include "fmi2Functions.h"
#include "fmi3Functions.h"
#ifdef NATIVE_HOST_LINALG
#include "gear_linalg.h"
#endif

#define MAX_PARAMS 64

typedef struct {
    int version;
    void *lib;
    void *inst;
    const char *token;
    /* FMI 2.0 */
    fmi2InstantiateTYPE *i2;
    fmi2FreeInstanceTYPE *free2;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter2;
    fmi2ExitInitializationModeTYPE *exit2;
    fmi2SetRealTYPE *set2;
    fmi2GetRealTYPE *get2;
    fmi2DoStepTYPE *step2;
    fmi2GetFMUstateTYPE *gets2;
    fmi2SetFMUstateTYPE *sets2;
    fmi2FreeFMUstateTYPE *frees2;
    fmi2SerializedFMUstateSizeTYPE *size2;
    fmi2SerializeFMUstateTYPE *ser2;
    fmi2DeSerializeFMUstateTYPE *deser2;
    fmi2TerminateTYPE *term2;
    /* FMI 3.0 */
    fmi3InstantiateCoSimulationTYPE *i3;
    fmi3FreeInstanceTYPE *free3;
    fmi3EnterInitializationModeTYPE *enter3;
    fmi3ExitInitializationModeTYPE *exit3;
    fmi3SetFloat64TYPE *set3;
    fmi3GetFloat64TYPE *get3;
    fmi3DoStepTYPE *step3;
    fmi3GetFMUStateTYPE *gets3;
    fmi3SetFMUStateTYPE *sets3;
    fmi3FreeFMUStateTYPE *frees3;
    fmi3SerializedFMUStateSizeTYPE *size3;
    fmi3SerializeFMUStateTYPE *ser3;
    fmi3DeserializeFMUStateTYPE *deser3;
    fmi3TerminateTYPE *term3;
} Fmu;

static void die(const char *what)
{
    fprintf(stderr, "native_host: %s failed\n", what);
    exit(1);
}

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "native_host: symbol %s missing\n", name);
        exit(1);
    }
    return p;
}

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...)
{
    (void)env;
    fprintf(stderr, "[%s %d %s] %s\n", name, (int)status, category, message);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category, message);
}

static const fmi2CallbackFunctions callbacks2 = {logger2, calloc, free, NULL, NULL};

static void load(Fmu *f, int version, const char *path, const char *token)
{
    memset(f, 0, sizeof *f);
    f->version = version;
    f->token = token;
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "native_host: %s\n", dlerror());
        exit(1);
    }
#define S(field, name) *(void **)(&f->field) = sym(f->lib, name)
    if (version == 2) {
        S(i2, "fmi2Instantiate"); S(free2, "fmi2FreeInstance"); S(setup2, "fmi2SetupExperiment");
        S(enter2, "fmi2EnterInitializationMode"); S(exit2, "fmi2ExitInitializationMode");
        S(set2, "fmi2SetReal"); S(get2, "fmi2GetReal"); S(step2, "fmi2DoStep");
        S(gets2, "fmi2GetFMUstate"); S(sets2, "fmi2SetFMUstate"); S(frees2, "fmi2FreeFMUstate");
        S(size2, "fmi2SerializedFMUstateSize"); S(ser2, "fmi2SerializeFMUstate");
        S(deser2, "fmi2DeSerializeFMUstate"); S(term2, "fmi2Terminate");
    } else {
        S(i3, "fmi3InstantiateCoSimulation"); S(free3, "fmi3FreeInstance");
        S(enter3, "fmi3EnterInitializationMode"); S(exit3, "fmi3ExitInitializationMode");
        S(set3, "fmi3SetFloat64"); S(get3, "fmi3GetFloat64"); S(step3, "fmi3DoStep");
        S(gets3, "fmi3GetFMUState"); S(sets3, "fmi3SetFMUState"); S(frees3, "fmi3FreeFMUState");
        S(size3, "fmi3SerializedFMUStateSize"); S(ser3, "fmi3SerializeFMUState");
        S(deser3, "fmi3DeserializeFMUState"); S(term3, "fmi3Terminate");
    }
#undef S
}

static void instantiate(Fmu *f)
{
    const char *resources = getenv("FMU_RESOURCES");
    if (!resources)
        resources = "";
    if (f->version == 2)
        f->inst = f->i2("gear", fmi2CoSimulation, f->token, resources, &callbacks2, fmi2False, fmi2False);
    else
        f->inst = f->i3("gear", f->token, resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger3, NULL);
    if (!f->inst)
        die("instantiate");
}

static void set_real(Fmu *f, unsigned vr, double x)
{
    int bad = f->version == 2 ? f->set2(f->inst, &vr, 1, &x) != fmi2OK : f->set3(f->inst, &vr, 1, &x, 1) != fmi3OK;
    if (bad)
        die("setReal");
}

static void initialise(Fmu *f, int np, const unsigned *pvr, const double *pval, const double *tau, unsigned vr_tau)
{
    int i;
    if (f->version == 2 && (f->setup2(f->inst, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
                            || f->enter2(f->inst) != fmi2OK))
        die("enterInitializationMode");
    if (f->version == 3 && f->enter3(f->inst, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK)
        die("enterInitializationMode");
    for (i = 0; i < np; i++)
        set_real(f, pvr[i], pval[i]);
    for (i = 0; i < 3; i++)
        set_real(f, vr_tau + (unsigned)i, tau[i]);
    if (f->version == 2 ? f->exit2(f->inst) != fmi2OK : f->exit3(f->inst) != fmi3OK)
        die("exitInitializationMode");
}

/* one set + doStep + get */
static void step(Fmu *f, double t, double h, unsigned vr_tau, const double *tau, unsigned vr_out, double *out)
{
    static const unsigned off[10] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9};
    unsigned vin[3], vout[10];
    int i;
    fmi3Boolean ev, term, early;
    fmi3Float64 last;
    for (i = 0; i < 3; i++)
        vin[i] = vr_tau + (unsigned)i;
    for (i = 0; i < 10; i++)
        vout[i] = vr_out + off[i];
    if (f->version == 2) {
        if (f->set2(f->inst, vin, 3, tau) != fmi2OK || f->step2(f->inst, t, h, fmi2True) != fmi2OK
            || f->get2(f->inst, vout, 10, out) != fmi2OK)
            die("set/doStep/get");
    } else {
        if (f->set3(f->inst, vin, 3, tau, 3) != fmi3OK
            || f->step3(f->inst, t, h, fmi3True, &ev, &term, &early, &last) != fmi3OK
            || f->get3(f->inst, vout, 10, out, 10) != fmi3OK)
            die("set/doStep/get");
    }
}

static void release(Fmu *f)
{
    if (f->version == 2) {
        f->term2(f->inst);
        f->free2(f->inst);
    } else {
        f->term3(f->inst);
        f->free3(f->inst);
    }
    f->inst = NULL;
}

/* serialise the current FMU state into a malloc'ed buffer */
static unsigned char *save(Fmu *f, size_t *size)
{
    unsigned char *buf;
    if (f->version == 2) {
        fmi2FMUstate s = NULL;
        if (f->gets2(f->inst, &s) != fmi2OK || f->size2(f->inst, s, size) != fmi2OK)
            die("getFMUstate");
        buf = (unsigned char *)malloc(*size);
        if (!buf || f->ser2(f->inst, s, (fmi2Byte *)buf, *size) != fmi2OK)
            die("serializeFMUstate");
        f->frees2(f->inst, &s);
    } else {
        fmi3FMUState s = NULL;
        if (f->gets3(f->inst, &s) != fmi3OK || f->size3(f->inst, s, size) != fmi3OK)
            die("getFMUState");
        buf = (unsigned char *)malloc(*size);
        if (!buf || f->ser3(f->inst, s, buf, *size) != fmi3OK)
            die("serializeFMUState");
        f->frees3(f->inst, &s);
    }
    return buf;
}

/* deserialise and set a state; 1 when the FMU accepted it */
static int try_restore(Fmu *f, const unsigned char *buf, size_t size)
{
    int ok;
    if (f->version == 2) {
        fmi2FMUstate s = NULL;
        ok = f->deser2(f->inst, (const fmi2Byte *)buf, size, &s) == fmi2OK && f->sets2(f->inst, s) == fmi2OK;
        if (s)
            f->frees2(f->inst, &s);
    } else {
        fmi3FMUState s = NULL;
        ok = f->deser3(f->inst, buf, size, &s) == fmi3OK && f->sets3(f->inst, s) == fmi3OK;
        if (s)
            f->frees3(f->inst, &s);
    }
    return ok;
}

/* corrupt copies of a state (truncated at every 8th byte, each byte flipped in turn) must be refused
 * or, where a flipped byte is only a value, accepted: never crash. 1 when the FMU survived all */
static int corrupt_states(Fmu *f, const unsigned char *buf, size_t size)
{
    unsigned char *bad = (unsigned char *)malloc(size);
    size_t k;
    if (!bad)
        return 0;
    for (k = 0; k < size; k += 8)
        if (try_restore(f, buf, k))
            return 0;   /* a truncated state is never accepted */
    for (k = 0; k < size; k += 7) {
        memcpy(bad, buf, size);
        bad[k] ^= 0x5a;
        try_restore(f, bad, size);
    }
    free(bad);
    return 1;
}

#ifndef _WIN32
typedef struct {
    Fmu fmu;
    int np, n;
    const unsigned *pvr;
    const double *pval;
    double tau[3], dt, out[10];
    unsigned vr_tau, vr_out;
} Job;

/* one complete run (instantiate, initialise, N steps, free); the last outputs in job->out */
static void *run_job(void *arg)
{
    Job *j = (Job *)arg;
    int k;
    instantiate(&j->fmu);
    initialise(&j->fmu, j->np, j->pvr, j->pval, j->tau, j->vr_tau);
    for (k = 0; k < j->n; k++)
        step(&j->fmu, k * j->dt, (k + 1) * j->dt - k * j->dt, j->vr_tau, j->tau, j->vr_out, j->out);
    release(&j->fmu);
    return NULL;
}

static int threads_mode(const Fmu *f, int np, const unsigned *pvr, const double *pval, const double *tau,
                        double dt, int n, unsigned vr_tau, unsigned vr_out)
{
    Job par[4], seq[4];
    pthread_t th[4];
    int i, k, same = 1;
    for (i = 0; i < 4; i++) {
        Job j;
        memset(&j, 0, sizeof j);
        j.fmu = *f;
        j.fmu.inst = NULL;
        j.np = np; j.pvr = pvr; j.pval = pval; j.n = n; j.dt = dt; j.vr_tau = vr_tau; j.vr_out = vr_out;
        for (k = 0; k < 3; k++)
            j.tau[k] = tau[k] * (i + 1);
        par[i] = seq[i] = j;
    }
    for (i = 0; i < 4; i++)
        if (pthread_create(&th[i], NULL, run_job, &par[i]) != 0)
            die("pthread_create");
    for (i = 0; i < 4; i++)
        pthread_join(th[i], NULL);
    for (i = 0; i < 4; i++) {
        run_job(&seq[i]);
        same &= memcmp(par[i].out, seq[i].out, sizeof par[i].out) == 0;
    }
    printf("%s\n", same ? "identical" : "DIFFERENT");
    return same ? 0 : 1;
}
#endif

#ifdef NATIVE_HOST_LINALG
static void print_row(const char *name, int n, const double *x)
{
    int i;
    if (name)
        printf("%s", name);
    for (i = 0; i < n; i++)
        printf(i || name ? " %.17g" : "%.17g", x[i]);
    printf("\n");
}

static int eigen_mode(void)
{
    int n, i, rc;
    size_t nn;
    double *A, *Ab, *V, *Vinv, *d, *wr, *wi;
    if (scanf("%d", &n) != 1 || n < 1 || n > 4096)
        return 2;
    nn = (size_t)n * n;
    A = (double *)malloc(sizeof(double) * (4 * nn + 3 * (size_t)n));
    if (!A)
        die("malloc");
    Ab = A + nn; V = Ab + nn; Vinv = V + nn; d = Vinv + nn; wr = d + n; wi = wr + n;
    for (i = 0; i < (int)nn; i++)
        if (scanf("%lf", &A[i]) != 1)
            return 2;
    if (gear_balance_scaling(n, A, d) != 0)
        die("gear_balance_scaling");
    memcpy(Ab, A, sizeof(double) * nn);
    if ((rc = gear_eigen(n, A, wr, wi, V)) != 0) {
        fprintf(stderr, "native_host: gear_eigen returned %d\n", rc);
        return 1;
    }
    if (gear_inverse(n, V, Vinv) != 0)
        die("gear_inverse");
    for (i = 0; i < 2; i++)
        if (gear_eigen_refine(n, Ab, wr, wi, V, Vinv) != 0 || gear_inverse(n, V, Vinv) != 0)
            die("gear_eigen_refine");
    print_row("d", n, d);
    print_row("wr", n, wr);
    print_row("wi", n, wi);
    printf("cond %.17g\n", gear_eigenvector_condition(n, wi, V, Vinv));
    for (i = 0; i < n; i++)
        print_row(NULL, n, V + (size_t)i * n);
    for (i = 0; i < n; i++)
        print_row(NULL, n, Ab + (size_t)i * n);
    free(A);
    return 0;
}
#endif

int main(int argc, char **argv)
{
    Fmu f;
    unsigned pvr[MAX_PARAMS], vr_tau, vr_out;
    double pval[MAX_PARAMS], tau[3], dt, out[10];
    int np = 0, n, k, i;
    const char *mode;
#ifdef NATIVE_HOST_LINALG
    if (argc == 2 && strcmp(argv[1], "eigen") == 0)
        return eigen_mode();
#endif
    if (argc < 12) {
        fprintf(stderr, "usage: native_host run|state|bench|benchh|threads 2|3 BINARY TOKEN N DT VR_TAU0 VR_OUT0 TAU_IN TAU_MID TAU_OUT [VR=VALUE ...]\n");
        return 2;
    }
    mode = argv[1];
    n = atoi(argv[5]);
    dt = strtod(argv[6], NULL);
    vr_tau = (unsigned)atoi(argv[7]);
    vr_out = (unsigned)atoi(argv[8]);
    for (i = 0; i < 3; i++)
        tau[i] = strtod(argv[9 + i], NULL);
    for (i = 12; i < argc && np < MAX_PARAMS; i++) {
        char *eq = strchr(argv[i], '=');
        if (!eq)
            return 2;
        pvr[np] = (unsigned)atoi(argv[i]);
        pval[np++] = strtod(eq + 1, NULL);
    }
    load(&f, atoi(argv[2]), argv[3], argv[4]);
#ifndef _WIN32
    if (strcmp(mode, "threads") == 0)
        return threads_mode(&f, np, pvr, pval, tau, dt, n, vr_tau, vr_out);
#endif
    instantiate(&f);
    initialise(&f, np, pvr, pval, tau, vr_tau);
    if (strcmp(mode, "run") == 0) {
        for (k = 0; k < n; k++) {
            double t = k * dt, t1 = (k + 1) * dt;
            step(&f, t, t1 - t, vr_tau, tau, vr_out, out);
            printf("%.17g", t1);
            for (i = 0; i < 10; i++)
                printf(",%.17g", out[i]);
            printf("\n");
        }
    } else if (strcmp(mode, "state") == 0) {
        static double first[100000][10];
        unsigned char *buf;
        size_t size;
        int half = n / 2, same = 1;
        if (n > 100000)
            return 2;
        for (k = 0; k < half; k++)
            step(&f, k * dt, (k + 1) * dt - k * dt, vr_tau, tau, vr_out, out);
        buf = save(&f, &size);
        for (k = half; k < n; k++)
            step(&f, k * dt, (k + 1) * dt - k * dt, vr_tau, tau, vr_out, first[k]);
        release(&f);
        instantiate(&f);
        if (!corrupt_states(&f, buf, size))
            die("refusing corrupt FMU states");
        if (!try_restore(&f, buf, size))
            die("setFMUstate");
        for (k = half; k < n; k++) {
            step(&f, k * dt, (k + 1) * dt - k * dt, vr_tau, tau, vr_out, out);
            same &= memcmp(out, first[k], sizeof out) == 0;
        }
        free(buf);
        printf("%s %lu bytes\n", same ? "identical" : "DIFFERENT", (unsigned long)size);
        if (!same)
            return 1;
#ifndef _WIN32
    } else if (strcmp(mode, "bench") == 0 || strcmp(mode, "benchh") == 0) {
        const int vary = strcmp(mode, "benchh") == 0;
        struct timespec a, b;
        double tsum = 0.0, t = 0.0;
        for (k = 0; k < 100; k++, t += dt)   /* warm up: the propagator of the step size is computed once */
            step(&f, t, dt, vr_tau, tau, vr_out, out);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < n; k++) {
            const double h = vary ? dt * (1.0 + 1e-7 * (k % 1000)) : dt;
            tau[0] = 100.0 + (k & 1);    /* the inputs change every step */
            step(&f, t, h, vr_tau, tau, vr_out, out);
            t += h;
            tsum += out[9];
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        printf("%.1f ns per set+doStep+get (checksum %.6g)\n",
               ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / n, tsum);
#endif
    } else {
        return 2;
    }
    release(&f);
    dlclose(f.lib);
    return 0;
}
