/* FMI 3.0 co-simulation layer of GearTransmissionNative: translates value references (vr 0 is
 * "time", variable k of the table has vr k + 1), types and status codes to the FMI-independent
 * instance (gear_instance.c). Model exchange and scheduled execution are not offered; their
 * functions exist (every FMI 3.0 binary exports all) and return fmi3Error. */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "gear_constants.h"
#include "gear_instance.h"

#define VR_OFFSET GEAR_FMI3_VR_OFFSET   /* variable k of the table has value reference k + VR_OFFSET */
#define TIME_VR GEAR_FMI3_TIME_VR

typedef struct {
    GearInstance *gear;
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
} Fmi3Inst;

static void log_message(void *env, GearStatus status, const char *category, const char *message)
{
    Fmi3Inst *c = (Fmi3Inst *)env;
    if (c->logger)
        c->logger(c->env, (fmi3Status)status, category, message);
}

#define GEAR(c) (((Fmi3Inst *)(c))->gear)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories, const fmi3String categories[])
{
    (void)nCategories;
    (void)categories;
    if (!instance)
        return fmi3Error;
    GEAR(instance)->logging_on = loggingOn != fmi3False;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", "GearTransmissionNative supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Fmi3Inst *c;
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    c = (Fmi3Inst *)calloc(1, sizeof(Fmi3Inst));
    if (!c)
        return NULL;
    c->logger = logMessage;
    c->env = instanceEnvironment;
    c->gear = gear_instance_new(instanceName, 3, c, log_message, loggingOn != fmi3False);
    if (!c->gear) {
        free(c);
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, GEAR_INSTANTIATION_TOKEN) != 0 || eventModeUsed) {
        gear_log(c->gear, GEAR_ERROR, eventModeUsed ? "GearTransmissionNative has no event mode (hasEventMode = false)"
                 : "the instantiationToken does not match this binary's (expected " GEAR_INSTANTIATION_TOKEN ")");
        gear_instance_free(c->gear);
        free(c);
        return NULL;
    }
    return c;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", "GearTransmissionNative supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    if (!instance)
        return;
    gear_instance_free(GEAR(instance));
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    return instance ? (fmi3Status)gear_enter_initialization(GEAR(instance), startTime) : fmi3Error;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    return instance ? (fmi3Status)gear_exit_initialization(GEAR(instance)) : fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    return instance ? (fmi3Status)gear_terminate(GEAR(instance)) : fmi3Error;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    if (!instance)
        return fmi3Error;
    gear_instance_reset(GEAR(instance));
    return fmi3OK;
}

/* ---- values ---------------------------------------------------------------------------------- */
static int index_of(fmi3Instance instance, fmi3ValueReference vr)
{
    if (vr < VR_OFFSET || vr >= GEAR_NVARS + VR_OFFSET) {
        gear_log(GEAR(instance), GEAR_ERROR, "unknown value reference %u", (unsigned)vr);
        return -1;
    }
    return (int)vr - VR_OFFSET;
}

static fmi3Status get_numbers(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, GearKind kind,
                              double *reals, fmi3Int32 *ints, fmi3Boolean *bools, size_t nValues)
{
    size_t i;
    if (!instance || (nvr && !vr) || nValues != nvr)
        return fmi3Error;
    for (i = 0; i < nvr; i++) {
        double x = 0.0;
        int k;
        if (reals && vr[i] == TIME_VR) {
            reals[i] = GEAR(instance)->t_comm;
            continue;
        }
        k = index_of(instance, vr[i]);
        if (k < 0 || gear_get_number(GEAR(instance), k, kind, &x) != GEAR_OK)
            return fmi3Error;
        if (reals)
            reals[i] = x;
        else if (ints)
            ints[i] = (fmi3Int32)x;
        else
            bools[i] = x != 0.0;
    }
    return fmi3OK;
}

static fmi3Status set_numbers(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, GearKind kind,
                              const double *reals, const fmi3Int32 *ints, const fmi3Boolean *bools, size_t nValues)
{
    size_t i;
    if (!instance || (nvr && !vr) || nValues != nvr)
        return fmi3Error;
    for (i = 0; i < nvr; i++) {
        int k = index_of(instance, vr[i]);
        double x = reals ? reals[i] : ints ? (double)ints[i] : (bools[i] ? 1.0 : 0.0);
        if (k < 0 || gear_set_number(GEAR(instance), k, kind, x) != GEAR_OK)
            return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[], size_t nValues)
{
    return get_numbers(instance, vr, nvr, GEAR_REAL, values, NULL, NULL, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[], size_t nValues)
{
    return get_numbers(instance, vr, nvr, GEAR_INTEGER, NULL, values, NULL, nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[], size_t nValues)
{
    return get_numbers(instance, vr, nvr, GEAR_BOOLEAN, NULL, NULL, values, nValues);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[], size_t nValues)
{
    return set_numbers(instance, vr, nvr, GEAR_REAL, values, NULL, NULL, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[], size_t nValues)
{
    return set_numbers(instance, vr, nvr, GEAR_INTEGER, NULL, values, NULL, nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean values[], size_t nValues)
{
    return set_numbers(instance, vr, nvr, GEAR_BOOLEAN, NULL, NULL, values, nValues);
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3String values[], size_t nValues)
{
    size_t i;
    if (!instance || (nvr && !vr) || nValues != nvr)
        return fmi3Error;
    for (i = 0; i < nvr; i++) {
        int k = index_of(instance, vr[i]);
        if (k < 0 || gear_get_string(GEAR(instance), k, &values[i]) != GEAR_OK)
            return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3String values[], size_t nValues)
{
    size_t i;
    if (!instance || (nvr && (!vr || !values)) || nValues != nvr)
        return fmi3Error;
    for (i = 0; i < nvr; i++) {
        int k = index_of(instance, vr[i]);
        if (k < 0 || gear_set_string(GEAR(instance), k, values[i]) != GEAR_OK)
            return fmi3Error;
    }
    return fmi3OK;
}

/* the types the FMU has no variable of */
static fmi3Status no_such_type(fmi3Instance instance, size_t nvr, const char *type)
{
    if (nvr == 0)
        return fmi3OK;
    if (instance)
        gear_log(GEAR(instance), GEAR_ERROR, "GearTransmissionNative has no %s variables", type);
    return fmi3Error;
}

#define NO_VARIABLES(NAME, T)                                                                           \
    fmi3Status fmi3Get##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, T values[],   \
                             size_t nValues)                                                            \
    {                                                                                                   \
        (void)vr; (void)values; (void)nValues;                                                          \
        return no_such_type(instance, nvr, #NAME);                                                      \
    }                                                                                                   \
    fmi3Status fmi3Set##NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const T values[], \
                             size_t nValues)                                                            \
    {                                                                                                   \
        (void)vr; (void)values; (void)nValues;                                                          \
        return no_such_type(instance, nvr, #NAME);                                                      \
    }

NO_VARIABLES(Float32, fmi3Float32)
NO_VARIABLES(Int8, fmi3Int8)
NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(Int64, fmi3Int64)
NO_VARIABLES(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues)
{
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(instance, nvr, "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(instance, nvr, "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
{
    (void)vr; (void)values;
    return no_such_type(instance, nvr, "Clock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[])
{
    (void)vr; (void)values;
    return no_such_type(instance, nvr, "Clock");
}

/* ---- FMU state (gear_instance.c, gear_state.c) ----------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return instance ? (fmi3Status)gear_get_fmu_state(GEAR(instance), (GearState **)FMUState) : fmi3Error;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return instance ? (fmi3Status)gear_set_fmu_state(GEAR(instance), (const GearState *)FMUState) : fmi3Error;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return instance ? (fmi3Status)gear_free_fmu_state(GEAR(instance), (GearState **)FMUState) : fmi3Error;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return instance ? (fmi3Status)gear_serialized_fmu_state_size(GEAR(instance), (const GearState *)FMUState, size)
                    : fmi3Error;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size)
{
    return instance ? (fmi3Status)gear_serialize_fmu_state(GEAR(instance), (const GearState *)FMUState,
                                                           serializedState, size) : fmi3Error;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size, fmi3FMUState *FMUState)
{
    return instance ? (fmi3Status)gear_deserialize_fmu_state(GEAR(instance), serializedState, size,
                                                             (GearState **)FMUState) : fmi3Error;
}

/* ---- stepping -------------------------------------------------------------------------------- */
fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    /* without event mode the FMU is in step mode after exitInitializationMode already */
    return instance && GEAR(instance)->mode == GEAR_STEPPING ? fmi3OK : fmi3Error;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    fmi3Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!instance)
        return fmi3Error;
    status = (fmi3Status)gear_do_step(GEAR(instance), currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded)
        *eventHandlingNeeded = fmi3False;
    if (terminateSimulation)
        *terminateSimulation = fmi3False;
    if (earlyReturn)
        *earlyReturn = fmi3False;
    if (lastSuccessfulTime)
        *lastSuccessfulTime = GEAR(instance)->t_comm;
    return status;
}

/* ---- not offered ----------------------------------------------------------------------------- */
static fmi3Status unsupported(fmi3Instance instance, const char *what)
{
    if (instance)
        gear_log(GEAR(instance), GEAR_ERROR, "%s is not supported by GearTransmissionNative (co-simulation only)", what);
    return fmi3Error;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterEventMode"); }
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { return unsupported(instance, "fmi3ExitConfigurationMode"); }
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { return unsupported(instance, "fmi3EvaluateDiscreteStates"); }
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { return unsupported(instance, "fmi3EnterContinuousTimeMode"); }

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 intervals[])
{
    (void)vr; (void)nvr; (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return unsupported(instance, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(instance, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates)
{
    (void)derivatives; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators; (void)nEventIndicators;
    return unsupported(instance, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{
    (void)nominals; (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition");
}
