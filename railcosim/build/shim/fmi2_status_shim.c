/*
 * fmi2_status_shim.c: FMI 2.0 co-simulation library that stands in front of pythonfmu 0.7's
 * binary and returns fmi2Error where FMI 2.0 requires it.
 *
 * Why: pythonfmu 0.7's C layer returns fmi2OK from every set, get, setup and mode call whatever
 * the Python callback returns, and fmi2Fatal if it raises. railcosim's FMI adapter
 * (fmus/fmi_adapter/glue.py) therefore refuses a call by logging a message with status
 * fmi2Error and changing nothing. This shim watches the log: a call that the real library
 * answered with fmi2OK or fmi2Warning but during which a message with status fmi2Error or
 * worse was logged returns fmi2Error. fmi2Discard, fmi2Fatal and fmi2Pending pass unchanged.
 *
 * Layout in the FMU: binaries/linux64/<id>.so is this shim, binaries/linux64/<id>_pythonfmu.so
 * is pythonfmu's library. The shim finds its own file with dladdr and loads the real library
 * from the name with "_pythonfmu" inserted before ".so" (RTLD_NOW | RTLD_LOCAL), once per
 * process (per copy of the shim), at the first call that needs it.
 *
 * Per instance the shim allocates a wrapper {real component, host callbacks, worst status
 * logged in the current call}; the host holds the wrapper as its fmi2Component. The real
 * library gets a copy of the host's callbacks whose logger records the status in the wrapper
 * (its componentEnvironment is the wrapper) and passes the already formatted message on to the
 * host's logger with the host's componentEnvironment (see recording_logger for the format).
 * The real library is instantiated with logging on whatever the host asks (pythonfmu 0.7
 * passes no message with logging off, so no error could be seen); the shim applies the host's
 * loggingOn and fmi2SetDebugLogging itself, and always passes on messages of status fmi2Error
 * or worse, so that an fmi2Error comes with its reason.
 *
 * Threads: one instance is used by one thread at a time (as FMI 2.0 allows hosts to assume);
 * the worst status is per wrapper, so instances in different threads do not interfere. The
 * library is loaded under pthread_once.
 *
 * The FMI 2.0 types are declared here (only what the calls below need) so that the shim
 * compiles with a bare gcc and libc, without the standard's headers.
 */

#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* Every function of the FMI 2.0 co-simulation API, resolved from the real library. */
#define FMI2_FUNCTIONS(X)                                                                     \
    X(const char *, fmi2GetTypesPlatform, (void))                                             \
    X(const char *, fmi2GetVersion, (void))                                                   \
    X(fmi2Status, fmi2SetDebugLogging, (fmi2Component, fmi2Boolean, size_t, const fmi2String[])) \
    X(fmi2Component, fmi2Instantiate, (fmi2String, fmi2Type, fmi2String, fmi2String,          \
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean)) \
    X(void, fmi2FreeInstance, (fmi2Component))                                                \
    X(fmi2Status, fmi2SetupExperiment, (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real,       \
                                        fmi2Boolean, fmi2Real))                               \
    X(fmi2Status, fmi2EnterInitializationMode, (fmi2Component))                               \
    X(fmi2Status, fmi2ExitInitializationMode, (fmi2Component))                                \
    X(fmi2Status, fmi2Terminate, (fmi2Component))                                             \
    X(fmi2Status, fmi2Reset, (fmi2Component))                                                 \
    X(fmi2Status, fmi2GetReal, (fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[])) \
    X(fmi2Status, fmi2GetInteger, (fmi2Component, const fmi2ValueReference[], size_t,         \
                                   fmi2Integer[]))                                            \
    X(fmi2Status, fmi2GetBoolean, (fmi2Component, const fmi2ValueReference[], size_t,         \
                                   fmi2Boolean[]))                                            \
    X(fmi2Status, fmi2GetString, (fmi2Component, const fmi2ValueReference[], size_t,          \
                                  fmi2String[]))                                              \
    X(fmi2Status, fmi2SetReal, (fmi2Component, const fmi2ValueReference[], size_t,            \
                                const fmi2Real[]))                                            \
    X(fmi2Status, fmi2SetInteger, (fmi2Component, const fmi2ValueReference[], size_t,         \
                                   const fmi2Integer[]))                                      \
    X(fmi2Status, fmi2SetBoolean, (fmi2Component, const fmi2ValueReference[], size_t,         \
                                   const fmi2Boolean[]))                                      \
    X(fmi2Status, fmi2SetString, (fmi2Component, const fmi2ValueReference[], size_t,          \
                                  const fmi2String[]))                                        \
    X(fmi2Status, fmi2GetFMUstate, (fmi2Component, fmi2FMUstate *))                           \
    X(fmi2Status, fmi2SetFMUstate, (fmi2Component, fmi2FMUstate))                             \
    X(fmi2Status, fmi2FreeFMUstate, (fmi2Component, fmi2FMUstate *))                          \
    X(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component, fmi2FMUstate, size_t *))        \
    X(fmi2Status, fmi2SerializeFMUstate, (fmi2Component, fmi2FMUstate, fmi2Byte[], size_t))   \
    X(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component, const fmi2Byte[], size_t,          \
                                            fmi2FMUstate *))                                  \
    X(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component, const fmi2ValueReference[],   \
                                                 size_t, const fmi2ValueReference[], size_t,  \
                                                 const fmi2Real[], fmi2Real[]))               \
    X(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component, const fmi2ValueReference[],    \
                                                size_t, const fmi2Integer[], const fmi2Real[])) \
    X(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component, const fmi2ValueReference[],   \
                                                 size_t, const fmi2Integer[], fmi2Real[]))    \
    X(fmi2Status, fmi2DoStep, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))               \
    X(fmi2Status, fmi2CancelStep, (fmi2Component))                                            \
    X(fmi2Status, fmi2GetStatus, (fmi2Component, const fmi2StatusKind, fmi2Status *))         \
    X(fmi2Status, fmi2GetRealStatus, (fmi2Component, const fmi2StatusKind, fmi2Real *))       \
    X(fmi2Status, fmi2GetIntegerStatus, (fmi2Component, const fmi2StatusKind, fmi2Integer *)) \
    X(fmi2Status, fmi2GetBooleanStatus, (fmi2Component, const fmi2StatusKind, fmi2Boolean *)) \
    X(fmi2Status, fmi2GetStringStatus, (fmi2Component, const fmi2StatusKind, fmi2String *))

#define DECLARE_POINTER(ret, name, args) ret(*name) args;
static struct {
    FMI2_FUNCTIONS(DECLARE_POINTER)
} real;
#undef DECLARE_POINTER

static pthread_once_t load_once = PTHREAD_ONCE_INIT;
static void *real_library = NULL;
static char load_failure[8192] = "";

/* Load the real library next to this file and resolve every function; on failure leave the
 * reason in load_failure (a missing function leaves its pointer NULL and is reported when
 * called, so an FMU without, e.g., the derivative calls still loads). */
static void load_real_library(void) {
    Dl_info self;
    if (!dladdr((void *)&load_real_library, &self) || self.dli_fname == NULL) {
        snprintf(load_failure, sizeof load_failure,
                 "fmi2 status shim: dladdr cannot find the shim's own file");
        return;
    }
    const char *name = self.dli_fname;
    size_t length = strlen(name);
    if (length < 3 || strcmp(name + length - 3, ".so") != 0) {
        snprintf(load_failure, sizeof load_failure,
                 "fmi2 status shim: own file %s does not end in .so", name);
        return;
    }
    char path[4096];
    if (snprintf(path, sizeof path, "%.*s_pythonfmu.so", (int)(length - 3), name) >=
        (int)sizeof path) {
        snprintf(load_failure, sizeof load_failure, "fmi2 status shim: path too long");
        return;
    }
    real_library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (real_library == NULL) {
        snprintf(load_failure, sizeof load_failure, "fmi2 status shim: cannot load %s: %s",
                 path, dlerror());
        return;
    }
#define RESOLVE(ret, function, args) *(void **)(&real.function) = dlsym(real_library, #function);
    FMI2_FUNCTIONS(RESOLVE)
#undef RESOLVE
}

static int loaded(void) {
    pthread_once(&load_once, load_real_library);
    return real_library != NULL;
}

typedef struct {
    fmi2Component component;                /* the real library's instance */
    fmi2CallbackFunctions host;             /* the host's callbacks, as given */
    fmi2CallbackFunctions towards_real;     /* what the real library got */
    char *instance_name;
    fmi2Boolean host_logging;               /* loggingOn as the host last asked for it */
    fmi2Status worst;                       /* worst status logged in the current call */
} Wrapper;

/* `text` with every '%' doubled, in `buffer` if it fits, else in malloc'ed memory (or NULL). */
static char *escape_percent(const char *text, char *buffer, size_t size) {
    size_t needed = 1;
    for (const char *p = text; *p; ++p) needed += (*p == '%') ? 2 : 1;
    char *out = needed <= size ? buffer : malloc(needed);
    if (out == NULL) return NULL;
    char *q = out;
    for (const char *p = text; *p; ++p) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    return out;
}

/* Logger given to the real library: record the status, pass the message to the host.
 *
 * The message is formatted here (vsnprintf) and handed on as the host logger's format string
 * with every '%' doubled and no arguments, not as "%s" plus an argument: a host whose logger
 * cannot read variadic arguments (every ctypes host, e.g. fmpy) sees only the format string,
 * and would otherwise log "%s". A printf-style host prints the original text; this is also
 * exactly what pythonfmu 0.7 passes to the host without the shim. */
static void recording_logger(fmi2ComponentEnvironment environment, fmi2String instance_name,
                             fmi2Status status, fmi2String category, fmi2String message, ...) {
    Wrapper *wrapper = (Wrapper *)environment;
    if (wrapper == NULL) return;
    if (status > wrapper->worst) wrapper->worst = status;
    /* The real library always logs (see fmi2Instantiate); the host's loggingOn applies here,
     * except that the reason of an fmi2Error always reaches the host with the status. */
    if (wrapper->host.logger == NULL || (!wrapper->host_logging && status < fmi2Error)) return;
    if (message == NULL) message = "";
    char formatted_buffer[2048], escaped_buffer[4096];
    char *formatted = formatted_buffer;
    va_list args;
    va_start(args, message);
    int needed = vsnprintf(formatted_buffer, sizeof formatted_buffer, message, args);
    va_end(args);
    if (needed < 0) {
        formatted = (char *)message;
    } else if ((size_t)needed >= sizeof formatted_buffer) {
        char *heap = malloc((size_t)needed + 1);
        if (heap != NULL) {
            va_start(args, message);
            vsnprintf(heap, (size_t)needed + 1, message, args);
            va_end(args);
            formatted = heap;
        }
    }
    char *escaped = escape_percent(formatted, escaped_buffer, sizeof escaped_buffer);
    if (escaped != NULL)
        wrapper->host.logger(wrapper->host.componentEnvironment, instance_name, status, category,
                             escaped);
    else
        wrapper->host.logger(wrapper->host.componentEnvironment, instance_name, status, category,
                             "%s", formatted);
    if (escaped != NULL && escaped != escaped_buffer) free(escaped);
    if (formatted != formatted_buffer && formatted != message) free(formatted);
}

/* Status the host sees: an OK or Warning during which an error was logged is fmi2Error. */
static fmi2Status checked(const Wrapper *wrapper, fmi2Status status) {
    if ((status == fmi2OK || status == fmi2Warning) && wrapper->worst >= fmi2Error)
        return fmi2Error;
    return status;
}

static fmi2Status missing(Wrapper *wrapper, const char *function) {
    if (wrapper != NULL && wrapper->host.logger != NULL)
        wrapper->host.logger(wrapper->host.componentEnvironment, wrapper->instance_name,
                             fmi2Error, "logStatusError", "%s",
                             real_library == NULL ? load_failure : function);
    return fmi2Error;
}

EXPORT const char *fmi2GetTypesPlatform(void) {
    return loaded() && real.fmi2GetTypesPlatform ? real.fmi2GetTypesPlatform() : "default";
}

EXPORT const char *fmi2GetVersion(void) {
    return loaded() && real.fmi2GetVersion ? real.fmi2GetVersion() : "2.0";
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instance_name, fmi2Type type, fmi2String guid,
                                     fmi2String resource_location,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean logging_on) {
    if (!loaded() || real.fmi2Instantiate == NULL) {
        if (functions != NULL && functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instance_name, fmi2Error,
                              "logStatusError", "%s",
                              real_library == NULL ? load_failure
                                                   : "fmi2 status shim: no fmi2Instantiate");
        return NULL;
    }
    Wrapper *wrapper = calloc(1, sizeof *wrapper);
    if (wrapper == NULL) return NULL;
    if (functions != NULL) wrapper->host = *functions;
    wrapper->instance_name = strdup(instance_name ? instance_name : "");
    wrapper->towards_real = wrapper->host;
    wrapper->towards_real.logger = recording_logger;
    wrapper->towards_real.componentEnvironment = wrapper;
    wrapper->worst = fmi2OK;
    wrapper->host_logging = logging_on;
    /* pythonfmu 0.7 sends no message at all with logging off, and the shim reads the statuses
     * of the messages: the real library always logs, and the shim filters for the host. */
    wrapper->component = real.fmi2Instantiate(instance_name, type, guid, resource_location,
                                              &wrapper->towards_real, visible, 1);
    if (wrapper->component == NULL) {
        free(wrapper->instance_name);
        free(wrapper);
        return NULL;
    }
    return wrapper;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Wrapper *wrapper = (Wrapper *)c;
    if (wrapper == NULL) return;
    if (real.fmi2FreeInstance != NULL) real.fmi2FreeInstance(wrapper->component);
    free(wrapper->instance_name);
    free(wrapper);
}

/* Every other call: reset the worst status, call the real function on the real component,
 * check the status. PARAMS are the parameters after the component, ARGS their names. */
#define WRAP(function, PARAMS, ARGS)                                                          \
    EXPORT fmi2Status function PARAMS {                                                       \
        Wrapper *wrapper = (Wrapper *)c;                                                      \
        if (wrapper == NULL) return fmi2Error;                                                \
        if (real.function == NULL) return missing(wrapper, "fmi2 status shim: no " #function); \
        wrapper->worst = fmi2OK;                                                              \
        return checked(wrapper, real.function ARGS);                                          \
    }

/* The host's loggingOn is applied by the shim; the real library keeps logging (all categories
 * when the host switches logging off, so that errors are still seen). */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[]) {
    Wrapper *wrapper = (Wrapper *)c;
    if (wrapper == NULL) return fmi2Error;
    if (real.fmi2SetDebugLogging == NULL)
        return missing(wrapper, "fmi2 status shim: no fmi2SetDebugLogging");
    wrapper->worst = fmi2OK;
    fmi2Status status = on ? real.fmi2SetDebugLogging(wrapper->component, 1, n, categories)
                           : real.fmi2SetDebugLogging(wrapper->component, 1, 0, NULL);
    wrapper->host_logging = on;
    return checked(wrapper, status);
}
WRAP(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                           fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop),
     (wrapper->component, tolerance_defined, tolerance, start, stop_defined, stop))
WRAP(fmi2EnterInitializationMode, (fmi2Component c), (wrapper->component))
WRAP(fmi2ExitInitializationMode, (fmi2Component c), (wrapper->component))
WRAP(fmi2Terminate, (fmi2Component c), (wrapper->component))
WRAP(fmi2Reset, (fmi2Component c), (wrapper->component))
WRAP(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                      const fmi2Integer v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                      const fmi2Boolean v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                     const fmi2String v[]),
     (wrapper->component, vr, n, v))
WRAP(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state), (wrapper->component, state))
WRAP(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state), (wrapper->component, state))
WRAP(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state), (wrapper->component, state))
WRAP(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, size_t *size),
     (wrapper->component, state, size))
WRAP(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t n),
     (wrapper->component, state, bytes, n))
WRAP(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t n,
                               fmi2FMUstate *state),
     (wrapper->component, bytes, n, state))
WRAP(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference unknowns[],
                                    size_t n_unknowns, const fmi2ValueReference knowns[],
                                    size_t n_knowns, const fmi2Real dv_known[],
                                    fmi2Real dv_unknown[]),
     (wrapper->component, unknowns, n_unknowns, knowns, n_knowns, dv_known, dv_unknown))
WRAP(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Integer order[], const fmi2Real v[]),
     (wrapper->component, vr, n, order, v))
WRAP(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                    const fmi2Integer order[], fmi2Real v[]),
     (wrapper->component, vr, n, order, v))
WRAP(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior),
     (wrapper->component, t, h, no_prior))
WRAP(fmi2CancelStep, (fmi2Component c), (wrapper->component))
WRAP(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind kind, fmi2Status *value),
     (wrapper->component, kind, value))
WRAP(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind kind, fmi2Real *value),
     (wrapper->component, kind, value))
WRAP(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value),
     (wrapper->component, kind, value))
WRAP(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value),
     (wrapper->component, kind, value))
WRAP(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind kind, fmi2String *value),
     (wrapper->component, kind, value))

/* pythonfmu's extra export (docs/hosts.md: calling it avoids a teardown abort). */
EXPORT void finalizePythonInterpreter(void) {
    if (!loaded()) return;
    void (*finalize)(void) = (void (*)(void))dlsym(real_library, "finalizePythonInterpreter");
    if (finalize != NULL) finalize();
}
