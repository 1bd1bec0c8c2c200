/* FMI 2.0 co-simulation layer of GearTransmissionNative: translates value references, types and
 * status codes to the FMI-independent instance (gear_instance.c). Model exchange is not offered. */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "gear_instance.h"

typedef struct {
    GearInstance *gear;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
} Fmi2Instance;

/* the FMI 2.0 logger treats the message as a printf format: escape '%' */
static void log_message(void *env, GearStatus status, const char *category, const char *message)
{
    Fmi2Instance *c = (Fmi2Instance *)env;
    char buf[4200];
    size_t i, j = 0;
    if (!c->logger)
        return;
    for (i = 0; message[i] && j + 2 < sizeof buf; i++) {
        if (message[i] == '%')
            buf[j++] = '%';
        buf[j++] = message[i];
    }
    buf[j] = '\0';
    c->logger(c->env, c->gear->name, (fmi2Status)status, category, buf);
}

#define GEAR(c) (((Fmi2Instance *)(c))->gear)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    if (!c)
        return fmi2Error;
    GEAR(c)->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Fmi2Instance *c;
    (void)fmuResourceLocation;
    (void)visible;
    c = (Fmi2Instance *)calloc(1, sizeof(Fmi2Instance));
    if (!c)
        return NULL;
    c->logger = functions ? functions->logger : NULL;
    c->env = functions ? functions->componentEnvironment : NULL;
    c->gear = gear_instance_new(instanceName, 2, c, log_message, loggingOn != fmi2False);
    if (!c->gear) {
        free(c);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation || !fmuGUID || strcmp(fmuGUID, GEAR_INSTANTIATION_TOKEN) != 0) {
        gear_log(c->gear, GEAR_ERROR, fmuType != fmi2CoSimulation
                 ? "GearTransmissionNative supports co-simulation only"
                 : "the GUID does not match this binary's (expected " GEAR_INSTANTIATION_TOKEN ")");
        gear_instance_free(c->gear);
        free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (!c)
        return;
    gear_instance_free(GEAR(c));
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!c)
        return fmi2Error;
    if (GEAR(c)->mode != GEAR_INSTANTIATED) {
        gear_log(GEAR(c), GEAR_ERROR, "setupExperiment is only allowed after instantiation or reset");
        return fmi2Error;
    }
    GEAR(c)->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return c ? (fmi2Status)gear_enter_initialization(GEAR(c), GEAR(c)->start_time) : fmi2Error;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return c ? (fmi2Status)gear_exit_initialization(GEAR(c)) : fmi2Error;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    return c ? (fmi2Status)gear_terminate(GEAR(c)) : fmi2Error;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    if (!c)
        return fmi2Error;
    gear_instance_reset(GEAR(c));
    return fmi2OK;
}

static fmi2Status get_numbers(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, GearKind kind,
                              double *reals, fmi2Integer *ints)
{
    size_t i;
    if (!c || (nvr && !vr))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        double x = 0.0;
        if (vr[i] >= GEAR_NVARS || gear_get_number(GEAR(c), (int)vr[i], kind, &x) != GEAR_OK) {
            if (vr[i] >= GEAR_NVARS)
                gear_log(GEAR(c), GEAR_ERROR, "unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (reals)
            reals[i] = x;
        else
            ints[i] = (fmi2Integer)x;
    }
    return fmi2OK;
}

static fmi2Status set_number(fmi2Component c, fmi2ValueReference vr, GearKind kind, double x)
{
    if (vr >= GEAR_NVARS) {
        gear_log(GEAR(c), GEAR_ERROR, "unknown value reference %u", (unsigned)vr);
        return fmi2Error;
    }
    return (fmi2Status)gear_set_number(GEAR(c), (int)vr, kind, x);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return get_numbers(c, vr, nvr, GEAR_REAL, value, NULL);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    return get_numbers(c, vr, nvr, GEAR_INTEGER, NULL, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    return get_numbers(c, vr, nvr, GEAR_BOOLEAN, NULL, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    size_t i;
    if (!c || (nvr && !vr))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= GEAR_NVARS) {
            gear_log(GEAR(c), GEAR_ERROR, "unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (gear_get_string(GEAR(c), (int)vr[i], &value[i]) != GEAR_OK)
            return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    size_t i;
    if (!c || (nvr && (!vr || !value)))
        return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (set_number(c, vr[i], GEAR_REAL, value[i]) != fmi2OK)
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    size_t i;
    if (!c || (nvr && (!vr || !value)))
        return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (set_number(c, vr[i], GEAR_INTEGER, (double)value[i]) != fmi2OK)
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    size_t i;
    if (!c || (nvr && (!vr || !value)))
        return fmi2Error;
    for (i = 0; i < nvr; i++)
        if (set_number(c, vr[i], GEAR_BOOLEAN, value[i] ? 1.0 : 0.0) != fmi2OK)
            return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    size_t i;
    if (!c || (nvr && (!vr || !value)))
        return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= GEAR_NVARS) {
            gear_log(GEAR(c), GEAR_ERROR, "unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (gear_set_string(GEAR(c), (int)vr[i], value[i]) != GEAR_OK)
            return fmi2Error;
    }
    return fmi2OK;
}

/* ---- FMU state (gear_instance.c, gear_state.c) ----------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return c ? (fmi2Status)gear_get_fmu_state(GEAR(c), (GearState **)FMUstate) : fmi2Error;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    return c ? (fmi2Status)gear_set_fmu_state(GEAR(c), (const GearState *)FMUstate) : fmi2Error;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return c ? (fmi2Status)gear_free_fmu_state(GEAR(c), (GearState **)FMUstate) : fmi2Error;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    return c ? (fmi2Status)gear_serialized_fmu_state_size(GEAR(c), (const GearState *)FMUstate, size) : fmi2Error;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    return c ? (fmi2Status)gear_serialize_fmu_state(GEAR(c), (const GearState *)FMUstate,
                                                    (unsigned char *)serializedState, size) : fmi2Error;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate)
{
    return c ? (fmi2Status)gear_deserialize_fmu_state(GEAR(c), (const unsigned char *)serializedState, size,
                                                      (GearState **)FMUstate) : fmi2Error;
}

/* ---- not offered (capability flags false in the modelDescription) ---------------------------- */
static fmi2Status unsupported(fmi2Component c, const char *what)
{
    if (c)
        gear_log(GEAR(c), GEAR_ERROR, "%s is not supported by GearTransmissionNative", what);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep (doStep is synchronous)");
}

/* ---- stepping -------------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    return c ? (fmi2Status)gear_do_step(GEAR(c), currentCommunicationPoint, communicationStepSize) : fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus (doStep is synchronous)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (c && s == fmi2LastSuccessfulTime && value) {
        *value = GEAR(c)->t_comm;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus for this status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (c && s == fmi2Terminated && value) {
        *value = fmi2False;   /* the FMU never ends the simulation by itself */
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetBooleanStatus for this status kind");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
