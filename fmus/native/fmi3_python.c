/*
 * fmi3_python.c - the FMI 3.0 co-simulation binary of the project's Python FMUs.
 *
 * The FMI 3.0 entry points over the core of the FMI 2.0 binary (fmi2_python.c, included
 * below): the same interpreter start-up in hosts that run no Python, the same thread state
 * kept per host thread, the same bridge, slave loading, log forwarding and failure paths.
 * The FMI 2.0 functions become static functions of this library that the FMI 3.0 ones call;
 * the slave is the same Python class (fmus/common.py), whose bundled copy in an FMI 3.0 FMU
 * serves the FMI 3.0 types: this binary calls pythonfmu3's slave protocol on it (get_float64,
 * set_float64, get_int32, set_int32, get_int64 and set_int64 for the Enumerations,
 * get_boolean, get_string, do_step, ...).
 *
 * What differs from FMI 2.0 here:
 *  - the logger: FMI 3.0's logMessage(instanceEnvironment, status, category, message) takes
 *    the message as it is (no printf format, no instance name); every message of an FMI 3.0
 *    instance names the FMI 3.0 functions and arguments (fmi2GetReal -> fmi3GetFloat64, ...);
 *  - fmi3EnterInitializationMode carries the experiment (tolerance, start and stop time) that
 *    FMI 2.0 set with fmi2SetupExperiment;
 *  - fmi3DoStep's out-arguments: no event handling, no early return, never a request to
 *    terminate; lastSuccessfulTime is the end of the last step taken;
 *  - fmi3Boolean is a C bool (one byte), converted to and from the core's int;
 *  - the resource location is a path, not a URI.
 * No event mode, clocks, intermediate updates, model exchange or scheduled execution: the
 * units have none of these (each such function returns fmi3Error and says so).
 */
#define FMI2_API static __attribute__((unused))
#define BINARY_ID "parafoil-cosim fmi3_python"
#define PY_GET_REAL "get_float64"
#define PY_SET_REAL "set_float64"
#define PY_GET_INTEGER "get_int32"
#define PY_SET_INTEGER "set_int32"
#include "fmi2_python.c"

#include <stdbool.h>

/* ------------------------------------------------------------------ FMI 3.0 types ---- */

typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef float fmi3Float32;
typedef double fmi3Float64;
typedef int8_t fmi3Int8;
typedef uint8_t fmi3UInt8;
typedef int16_t fmi3Int16;
typedef uint16_t fmi3UInt16;
typedef int32_t fmi3Int32;
typedef uint32_t fmi3UInt32;
typedef int64_t fmi3Int64;
typedef uint64_t fmi3UInt64;
typedef bool fmi3Boolean;
typedef char fmi3Char;
typedef const fmi3Char *fmi3String;
typedef uint8_t fmi3Byte;
typedef const fmi3Byte *fmi3Binary;
typedef bool fmi3Clock;

typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef enum { fmi3Independent, fmi3Constant, fmi3Fixed, fmi3Tunable, fmi3Discrete, fmi3Dependent } fmi3DependencyKind;
typedef enum { fmi3IntervalNotYetKnown, fmi3IntervalUnchanged, fmi3IntervalChanged } fmi3IntervalQualifier;

typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String);
typedef void (*fmi3IntermediateUpdateCallback)(fmi3InstanceEnvironment, fmi3Float64, fmi3Boolean, fmi3Boolean,
                                               fmi3Boolean, fmi3Boolean, fmi3Boolean *, fmi3Float64 *);
typedef void (*fmi3ClockUpdateCallback)(fmi3InstanceEnvironment);
typedef void (*fmi3LockPreemptionCallback)(void);
typedef void (*fmi3UnlockPreemptionCallback)(void);

/* ------------------------------------------------------------------ the logger ------- */

/* The host's logger of one instance: the core's FMI 2.0 logger callback is log3, with this
 * as its component environment. */
typedef struct {
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
} Host3;

/* The FMI 2.0 names the core and the slave use, and the FMI 3.0 names the host knows; the
 * specific ones first, then any other fmi2 function keeps its name with fmi3. */
static const char *const renames[][2] = {
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmi2GetReal", "fmi3GetFloat64"}, {"fmi2SetReal", "fmi3SetFloat64"},
    {"fmi2GetInteger", "fmi3GetInt32"}, {"fmi2SetInteger", "fmi3SetInt32"},
    {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"}, {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"},
    {"a file:// URI of the FMU's resources folder", "the path of the FMU's resources folder"},
    {"fmuResourceLocation", "resourcePath"}, {"fmuGUID", "instantiationToken"},
    {"fmi2", "fmi3"},
};

/* `message` with the FMI 2.0 names replaced (malloc'd; NULL when out of memory). */
static char *fmi3_names(const char *message) {
    size_t n = strlen(message);
    char *out = malloc(3 * n + 1);       /* no replacement is more than 2.5 times its length */
    if (out == NULL) return NULL;
    size_t k = 0;
    for (const char *p = message; *p;) {
        size_t i, m = 0;
        for (i = 0; i < sizeof renames / sizeof renames[0]; i++) {
            m = strlen(renames[i][0]);
            if (strncmp(p, renames[i][0], m) == 0) break;
        }
        if (i < sizeof renames / sizeof renames[0]) {
            size_t r = strlen(renames[i][1]);
            memcpy(out + k, renames[i][1], r);
            k += r;
            p += m;
        } else {
            out[k++] = *p++;
        }
    }
    out[k] = '\0';
    return out;
}

static void host_log(const Host3 *h, const char *name, fmi3Status status, const char *category,
                     const char *message) {
    char *text = fmi3_names(message);
    const char *t = text ? text : message;
    if (h == NULL || h->log == NULL)
        fprintf(stderr, "[%s] %s: %s\n", name ? name : "", category ? category : "", t);
    else
        h->log(h->env, status, category ? category : "logAll", t);
    free(text);
}

/* The core's logger: it hands over a printf format of the message with every '%' doubled. */
static void log3(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                 fmi2String format, ...) {
    size_t n = strlen(format);
    char stackbuf[1024];
    char *msg = n < sizeof stackbuf ? stackbuf : malloc(n + 1);
    if (msg == NULL) return;
    size_t k = 0;
    for (const char *p = format; *p; p++) {
        msg[k++] = *p;
        if (p[0] == '%' && p[1] == '%') p++;
    }
    msg[k] = '\0';
    host_log((const Host3 *)env, name, status == fmi2Pending ? fmi3OK : (fmi3Status)status, category, msg);
    if (msg != stackbuf) free(msg);
}

#define INSTANCE(inst_)                                                         \
    Component *c = (Component *)(inst_);                                        \
    if (c == NULL || c->magic != COMPONENT_MAGIC) return fmi3Error;

/* fmi3Error for a function the FMU does not provide, with the reason in the log. */
static fmi3Status unsupported(fmi3Instance inst, const char *fn, const char *why) {
    INSTANCE(inst);
    logf_(c, fmi2Error, "%s: %s", fn, why);
    return fmi3Error;
}

/* ------------------------------------------------------------------ instances -------- */

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

EXPORT fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed;              /* this FMU never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    Host3 *h = calloc(1, sizeof *h);
    if (h == NULL) return NULL;
    h->log = logMessage;
    h->env = instanceEnvironment;
    const char *name = instanceName ? instanceName : "";
    if (logMessage == NULL)
        fprintf(stderr, "fmi3InstantiateCoSimulation(%s): no logMessage callback given; messages go to stderr\n",
                name);
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        host_log(h, name, fmi3Error, "logStatusError", eventModeUsed
                 ? "fmi3InstantiateCoSimulation: eventModeUsed = true requested; this FMU has no event mode "
                   "(hasEventMode = false)"
                 : "fmi3InstantiateCoSimulation: intermediate variables requested; this FMU provides no "
                   "intermediate update (providesIntermediateUpdate = false)");
        free(h);
        return NULL;
    }
    /* the core takes a URI or a path in which it decodes %XX: keep a '%' of the path a '%' */
    char *location = NULL;
    if (resourcePath) {
        size_t n = 0;
        for (const char *p = resourcePath; *p; p++) n += (*p == '%') ? 3 : 1;
        location = malloc(n + 1);
        if (location == NULL) {
            free(h);
            return NULL;
        }
        char *q = location;
        for (const char *p = resourcePath; *p; p++) {
            if (*p == '%') {
                memcpy(q, "%25", 3);
                q += 3;
            } else {
                *q++ = *p;
            }
        }
        *q = '\0';
    }
    fmi2CallbackFunctions cb = {0};
    cb.logger = log3;
    cb.componentEnvironment = h;
    Component *c = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, location, &cb,
                                   visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    free(location);
    if (c == NULL) {
        free(h);
        return NULL;
    }
    return c;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible,
                                                 fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    Host3 h = {logMessage, instanceEnvironment};
    host_log(&h, instanceName, fmi3Error, "logStatusError",
             "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    Host3 h = {logMessage, instanceEnvironment};
    host_log(&h, instanceName, fmi3Error, "logStatusError",
             "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

EXPORT void fmi3FreeInstance(fmi3Instance instance) {
    Component *c = (Component *)instance;
    if (c == NULL || c->magic != COMPONENT_MAGIC) return;
    Host3 *h = (Host3 *)c->cb.componentEnvironment;   /* the log goes there until the end */
    fmi2FreeInstance(c);
    free(h);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                      const fmi3String categories[]) {
    return (fmi3Status)fmi2SetDebugLogging(instance, loggingOn ? fmi2True : fmi2False, nCategories, categories);
}

/* ------------------------------------------------------------------ modes ------------ */

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                              fmi3Float64 tolerance, fmi3Float64 startTime,
                                              fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    fmi2Status s = fmi2SetupExperiment(instance, toleranceDefined ? fmi2True : fmi2False, tolerance, startTime,
                                       stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (s > fmi2Warning) return (fmi3Status)s;
    fmi2Status s2 = fmi2EnterInitializationMode(instance);
    return (fmi3Status)(s2 > s ? s2 : s);
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)fmi2ExitInitializationMode(instance);
}

EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterEventMode", "this FMU has no event mode (hasEventMode = false)");
}

EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterStepMode", "this FMU has no event mode (hasEventMode = false): "
                       "it is in Step Mode after fmi3ExitInitializationMode");
}

EXPORT fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}

EXPORT fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)fmi2Terminate(instance); }

EXPORT fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)fmi2Reset(instance); }

/* ------------------------------------------------------------------ get/set ---------- */

/* FMI 3.0 passes the number of values besides the number of value references: with scalar
 * variables only, they are equal. */
#define SCALARS(fn, nvr, nValues)                                                          \
    INSTANCE(instance);                                                                    \
    if ((nValues) != (nvr)) {                                                              \
        logf_(c, fmi2Error, "%s: %zu values for %zu value references; every variable of this " \
              "FMU is a scalar", fn, (size_t)(nValues), (size_t)(nvr));                    \
        return fmi3Error;                                                                  \
    }

EXPORT fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 fmi3Float64 values[], size_t nValues) {
    SCALARS("fmi3GetFloat64", nvr, nValues);
    return (fmi3Status)fmi2GetReal(instance, vr, nvr, values);
}

EXPORT fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 const fmi3Float64 values[], size_t nValues) {
    SCALARS("fmi3SetFloat64", nvr, nValues);
    return (fmi3Status)fmi2SetReal(instance, vr, nvr, values);
}

EXPORT fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Int32 values[], size_t nValues) {
    SCALARS("fmi3GetInt32", nvr, nValues);
    return (fmi3Status)fmi2GetInteger(instance, vr, nvr, (fmi2Integer *)values);
}

EXPORT fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Int32 values[], size_t nValues) {
    SCALARS("fmi3SetInt32", nvr, nValues);
    return (fmi3Status)fmi2SetInteger(instance, vr, nvr, (const fmi2Integer *)values);
}

static PyObject *s_get_int64, *s_set_int64;

static int intern3(void) {
    if (s_get_int64 == NULL) s_get_int64 = py.PyUnicode_InternFromString("get_int64");
    if (s_set_int64 == NULL) s_set_int64 = py.PyUnicode_InternFromString("set_int64");
    return s_get_int64 != NULL && s_set_int64 != NULL;
}

/* Int64: the Enumerations (their item numbers) */
EXPORT fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Int64 values[], size_t nValues) {
    SCALARS("fmi3GetInt64", nvr, nValues);
    if (c->instance == NULL) return (fmi3Status)fmi2GetInteger(instance, vr, nvr, NULL);  /* says why */
    if (nvr == 0) return fmi3OK;
    if (vr == NULL || values == NULL) {
        logf_(c, fmi2Error, "fmi3GetInt64: %zu value references but a NULL %s array", nvr,
              vr == NULL ? "value reference" : "value");
        return fmi3Error;
    }
    PyGILState_STATE g = enter();
    fmi2Status s = fmi2OK;
    PyObject *r = intern3() ? get_values(c, s_get_int64, vr, nvr, "fmi3GetInt64", &s) : NULL;
    if (r == NULL && s == fmi2OK) s = py_error(c, "fmi3GetInt64");
    if (r) {
        for (size_t i = 0; i < nvr; i++) {
            PyObject *item = py.PySequence_GetItem(r, (Py_ssize_t)i);
            long v = item ? py.PyLong_AsLong(item) : -1;
            XDECREF(item);
            if (v == -1 && py.PyErr_Occurred()) {
                s = py_error(c, "fmi3GetInt64");
                break;
            }
            values[i] = (fmi3Int64)v;
        }
    }
    XDECREF(r);
    drain_log(c);
    leave(g);
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Int64 values[], size_t nValues) {
    SCALARS("fmi3SetInt64", nvr, nValues);
    if (c->instance == NULL) return (fmi3Status)fmi2SetInteger(instance, vr, nvr, NULL);
    if (nvr == 0) return fmi3OK;
    if (vr == NULL || values == NULL) {
        logf_(c, fmi2Error, "fmi3SetInt64: %zu value references but a NULL %s array", nvr,
              vr == NULL ? "value reference" : "value");
        return fmi3Error;
    }
    PyGILState_STATE g = enter();
    fmi2Status s;
    if (!intern3()) {
        s = py_error(c, "fmi3SetInt64");
    } else {
        PyObject *t = py.PyTuple_New((Py_ssize_t)nvr);
        for (size_t i = 0; t && i < nvr; i++) {
            PyObject *v = py.PyLong_FromLong((long)values[i]);
            if (v == NULL || py.PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
                XDECREF(t);
                t = NULL;
            }
        }
        s = set_values(c, s_set_int64, vr, nvr, t, "fmi3SetInt64");
    }
    leave(g);
    return (fmi3Status)s;
}

#define SMALL 64

EXPORT fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 fmi3Boolean values[], size_t nValues) {
    SCALARS("fmi3GetBoolean", nvr, nValues);
    if (nvr > 0 && values == NULL) return (fmi3Status)fmi2GetBoolean(instance, vr, nvr, NULL);
    fmi2Boolean small[SMALL] = {0};
    fmi2Boolean *tmp = nvr <= SMALL ? small : malloc(nvr * sizeof *tmp);
    if (tmp == NULL) {
        logf_(c, fmi2Error, "fmi3GetBoolean: out of memory");
        return fmi3Error;
    }
    fmi2Status s = fmi2GetBoolean(instance, vr, nvr, tmp);
    if (s <= fmi2Warning)
        for (size_t i = 0; i < nvr; i++) values[i] = tmp[i] != fmi2False;
    if (tmp != small) free(tmp);
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                 const fmi3Boolean values[], size_t nValues) {
    SCALARS("fmi3SetBoolean", nvr, nValues);
    if (nvr > 0 && values == NULL) return (fmi3Status)fmi2SetBoolean(instance, vr, nvr, NULL);
    fmi2Boolean small[SMALL] = {0};
    fmi2Boolean *tmp = nvr <= SMALL ? small : malloc(nvr * sizeof *tmp);
    if (tmp == NULL) {
        logf_(c, fmi2Error, "fmi3SetBoolean: out of memory");
        return fmi3Error;
    }
    for (size_t i = 0; i < nvr; i++) tmp[i] = values[i] ? fmi2True : fmi2False;
    fmi2Status s = fmi2SetBoolean(instance, vr, nvr, tmp);
    if (tmp != small) free(tmp);
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3String values[], size_t nValues) {
    SCALARS("fmi3GetString", nvr, nValues);
    return (fmi3Status)fmi2GetString(instance, vr, nvr, values);
}

EXPORT fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3String values[], size_t nValues) {
    SCALARS("fmi3SetString", nvr, nValues);
    return (fmi3Status)fmi2SetString(instance, vr, nvr, values);
}

/* the types this FMU has no variables of */
#define NO_SUCH_TYPE(fn, type, ...)                                                               \
    EXPORT fmi3Status fn(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, __VA_ARGS__) { \
        INSTANCE(instance);                                                                       \
        if (nvr == 0) return fmi3OK;                                                              \
        logf_(c, fmi2Error, "%s: value reference %u is not a " type " variable (this FMU has none)", \
              #fn, vr ? vr[0] : 0u);                                                              \
        return fmi3Error;                                                                         \
    }

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
NO_SUCH_TYPE(fmi3GetFloat32, "Float32", fmi3Float32 values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetFloat32, "Float32", const fmi3Float32 values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetInt8, "Int8", fmi3Int8 values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetInt8, "Int8", const fmi3Int8 values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetUInt8, "UInt8", fmi3UInt8 values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetUInt8, "UInt8", const fmi3UInt8 values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetInt16, "Int16", fmi3Int16 values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetInt16, "Int16", const fmi3Int16 values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetUInt16, "UInt16", fmi3UInt16 values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetUInt16, "UInt16", const fmi3UInt16 values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetUInt32, "UInt32", fmi3UInt32 values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetUInt32, "UInt32", const fmi3UInt32 values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetUInt64, "UInt64", fmi3UInt64 values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetUInt64, "UInt64", const fmi3UInt64 values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetBinary, "Binary", size_t valueSizes[], fmi3Binary values[], size_t nValues)
NO_SUCH_TYPE(fmi3SetBinary, "Binary", const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
NO_SUCH_TYPE(fmi3GetClock, "Clock", fmi3Clock values[])
NO_SUCH_TYPE(fmi3SetClock, "Clock", const fmi3Clock values[])
NO_SUCH_TYPE(fmi3GetIntervalDecimal, "Clock", fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
NO_SUCH_TYPE(fmi3GetIntervalFraction, "Clock", fmi3UInt64 counters[], fmi3UInt64 resolutions[],
             fmi3IntervalQualifier qualifiers[])
NO_SUCH_TYPE(fmi3GetShiftDecimal, "Clock", fmi3Float64 shifts[])
NO_SUCH_TYPE(fmi3GetShiftFraction, "Clock", fmi3UInt64 counters[], fmi3UInt64 resolutions[])
NO_SUCH_TYPE(fmi3SetIntervalDecimal, "Clock", const fmi3Float64 intervals[])
NO_SUCH_TYPE(fmi3SetIntervalFraction, "Clock", const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NO_SUCH_TYPE(fmi3SetShiftDecimal, "Clock", const fmi3Float64 shifts[])
NO_SUCH_TYPE(fmi3SetShiftFraction, "Clock", const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
#pragma GCC diagnostic pop

EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                                      size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies",
                       "not provided (the dependencies are in modelDescription.xml)");
}

EXPORT fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                              size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                              size_t elementIndicesOfIndependents[],
                                              fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return unsupported(instance, "fmi3GetVariableDependencies",
                       "not provided (the dependencies are in modelDescription.xml)");
}

/* ------------------------------------------------------------------ FMU state -------- */

EXPORT fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2GetFMUstate(instance, FMUState);
}

EXPORT fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return (fmi3Status)fmi2SetFMUstate(instance, FMUState);
}

EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2FreeFMUstate(instance, FMUState);
}

EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    return (fmi3Status)fmi2SerializedFMUstateSize(instance, FMUState, size);
}

EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                        size_t size) {
    return (fmi3Status)fmi2SerializeFMUstate(instance, FMUState, (fmi2Byte *)serializedState, size);
}

EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                          fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2DeSerializeFMUstate(instance, (const fmi2Byte *)serializedState, size, FMUState);
}

/* ------------------------------------------------------------------ derivatives ------ */

EXPORT fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                               size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                               const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                               size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative",
                       "not supported (providesDirectionalDerivatives is false)");
}

EXPORT fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                           size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                           const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                           size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative", "not supported (providesAdjointDerivatives is false)");
}

EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                           const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(instance, "fmi3GetOutputDerivatives", "not supported (maxOutputDerivativeOrder is 0)");
}

/* ------------------------------------------------------------------ stepping --------- */

EXPORT fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                             fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    INSTANCE(instance);
    fmi2Status s = fmi2DoStep(instance, currentCommunicationPoint, communicationStepSize,
                              noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;    /* the slave never asks to end */
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->last_successful_time;
    return (fmi3Status)s;
}

EXPORT fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                             fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return unsupported(instance, "fmi3ActivateModelPartition", "scheduled execution is not supported");
}

/* ------------------------------------------------------- model exchange (none) ------- */

#define NOT_ME "this FMU supports co-simulation only"

EXPORT fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterContinuousTimeMode", NOT_ME);
}

EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                              fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return unsupported(instance, "fmi3CompletedIntegratorStep", NOT_ME);
}

EXPORT fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return unsupported(instance, "fmi3SetTime", NOT_ME);
}

EXPORT fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx;
    return unsupported(instance, "fmi3SetContinuousStates", NOT_ME);
}

EXPORT fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    (void)dx; (void)nx;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives", NOT_ME);
}

EXPORT fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz) {
    (void)z; (void)nz;
    return unsupported(instance, "fmi3GetEventIndicators", NOT_ME);
}

EXPORT fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx;
    return unsupported(instance, "fmi3GetContinuousStates", NOT_ME);
}

EXPORT fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    (void)nominals; (void)nx;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates", NOT_ME);
}

EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nz) {
    (void)nz;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators", NOT_ME);
}

EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nx) {
    (void)nx;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates", NOT_ME);
}

EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return unsupported(instance, "fmi3EvaluateDiscreteStates", "this FMU has no event mode");
}

EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                           fmi3Boolean *terminateSimulation,
                                           fmi3Boolean *nominalsOfContinuousStatesChanged,
                                           fmi3Boolean *valuesOfContinuousStatesChanged,
                                           fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    return unsupported(instance, "fmi3UpdateDiscreteStates", "this FMU has no event mode");
}
