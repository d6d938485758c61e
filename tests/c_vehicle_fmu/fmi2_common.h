/*
 * The FMI 2.0 co-simulation calls that the C test FMUs share (instantiation, logging, mode
 * changes, FMU state copies, and the calls they do not support). Include it after defining
 *
 *   PARAMETER_COUNT, typedef Snapshot (plain data with double parameter[PARAMETER_COUNT],
 *   double start_time, time and int mode), DEFAULT_PARAMETER[PARAMETER_COUNT], MODEL_GUID;
 *
 * the including file defines the model's own calls: fmi2ExitInitializationMode, fmi2GetReal,
 * fmi2SetReal and fmi2DoStep, and fmi2SetRealInputDerivatives if INPUT_DERIVATIVES is defined. fmi2Get/Set/FreeFMUstate copy the whole Snapshot, so one saved
 * state can be restored any number of times.
 */

#ifndef RAILCOSIM_TEST_FMI2_COMMON_H
#define RAILCOSIM_TEST_FMI2_COMMON_H

#include <stddef.h>
#include <string.h>

#include "fmi2Functions.h"

enum Mode { MODE_INSTANTIATED, MODE_INITIALISATION, MODE_STEPPING, MODE_TERMINATED };

typedef struct {
    Snapshot now;
    fmi2CallbackFunctions functions;
    char instance_name[128];
    fmi2Boolean logging_on;
} Component;

/* The logger is variadic: the calls below pass printf arguments straight to it. */
#define LOG(c, status, category, ...)                                                      \
    do {                                                                                   \
        if ((c)->functions.logger != NULL && ((c)->logging_on || (status) != fmi2OK))      \
            (c)->functions.logger((c)->functions.componentEnvironment, (c)->instance_name, \
                                  (status), (category), __VA_ARGS__);                      \
    } while (0)

static int bad_component(fmi2Component c) { return c == NULL; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    if (bad_component(c)) return fmi2Error;
    ((Component *)c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Component *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL ||
        functions->freeMemory == NULL)
        return NULL;
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "only co-simulation is supported");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "GUID %s does not match the binary's %s",
                              fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    c = (Component *)functions->allocateMemory(1, sizeof(Component));
    if (c == NULL) return NULL;
    memset(c, 0, sizeof *c);
    c->functions = *functions;
    c->logging_on = loggingOn;
    strncpy(c->instance_name, instanceName ? instanceName : "", sizeof c->instance_name - 1);
    memcpy(c->now.parameter, DEFAULT_PARAMETER, sizeof DEFAULT_PARAMETER);
    c->now.mode = MODE_INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    if (bad_component(c)) return;
    ((Component *)c)->functions.freeMemory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Component *m = (Component *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (bad_component(c)) return fmi2Error;
    m->now.start_time = startTime;
    m->now.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    if (bad_component(c)) return fmi2Error;
    ((Component *)c)->now.mode = MODE_INITIALISATION;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    if (bad_component(c)) return fmi2Error;
    ((Component *)c)->now.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Component *m = (Component *)c;
    if (bad_component(c)) return fmi2Error;
    memset(&m->now, 0, sizeof m->now);
    memcpy(m->now.parameter, DEFAULT_PARAMETER, sizeof DEFAULT_PARAMETER);
    m->now.mode = MODE_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return bad_component(c) || nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return bad_component(c) || nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    return bad_component(c) || nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return bad_component(c) || nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return bad_component(c) || nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    return bad_component(c) || nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Component *m = (Component *)c;
    if (bad_component(c) || FMUstate == NULL) return fmi2Error;
    if (*FMUstate == NULL) {
        *FMUstate = m->functions.allocateMemory(1, sizeof(Snapshot));
        if (*FMUstate == NULL) {
            LOG(m, fmi2Error, "logStatusError", "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    memcpy(*FMUstate, &m->now, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    if (bad_component(c) || FMUstate == NULL) return fmi2Error;
    memcpy(&((Component *)c)->now, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    if (bad_component(c) || FMUstate == NULL) return fmi2Error;
    if (*FMUstate != NULL) ((Component *)c)->functions.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    (void)size;
    if (!bad_component(c)) LOG((Component *)c, fmi2Error, "logStatusError",
                               "canSerializeFMUstate is false");
    return fmi2Error;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte data[],
                                 size_t size) {
    (void)FMUstate;
    (void)data;
    (void)size;
    return fmi2SerializedFMUstateSize(c, NULL, NULL);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    (void)data;
    (void)size;
    (void)FMUstate;
    return fmi2SerializedFMUstateSize(c, NULL, NULL);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (!bad_component(c)) LOG((Component *)c, fmi2Error, "logStatusError",
                               "providesDirectionalDerivative is false");
    return fmi2Error;
}

#ifndef INPUT_DERIVATIVES /* else the model defines fmi2SetRealInputDerivatives */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    if (!bad_component(c)) LOG((Component *)c, fmi2Error, "logStatusError",
                               "canInterpolateInputs is false");
    return fmi2Error;
}
#endif

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    if (!bad_component(c)) LOG((Component *)c, fmi2Error, "logStatusError",
                               "maxOutputDerivativeOrder is 0");
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return bad_component(c) ? fmi2Error : fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    (void)c;
    return fmi2Discard; /* no asynchronous steps: nothing to report */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (bad_component(c) || s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = ((Component *)c)->now.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (bad_component(c) || s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False; /* a discarded step never ends the simulation of this FMU */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}

#endif
