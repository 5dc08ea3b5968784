/* A minimal FMI 2.0 co-simulation host in C, for testing that the project's pythonfmu
 * FMUs run outside Python (needs LD_PRELOAD of libpython, PYTHONHOME, PYTHONPATH: see
 * fmus/host_env.py).
 *
 * usage: host LIBRARY GUID RESOURCE_URI VR [STEPS [H]]
 *   dlopen LIBRARY (binaries/linux64/<id>.so of an extracted FMU), instantiate with
 *   loggingOn, step STEPS times (default 100) of H seconds (default 0.01) and print the
 *   Real with value reference VR before and after as "start <v>" / "end <v>".
 * exit status: 0 ok, 2 usage, 3 load/symbol error, 4 an FMI call failed.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef const char *fmi2String;
typedef int fmi2Boolean;
typedef double fmi2Real;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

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

typedef fmi2Component (*Instantiate_t)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*SetupExperiment_t)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean,
                                        fmi2Real);
typedef fmi2Status (*Component_t)(fmi2Component);
typedef fmi2Status (*DoStep_t)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef fmi2Status (*GetReal_t)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
typedef void (*FreeInstance_t)(fmi2Component);

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    printf("log [%s] status=%d category=%s: %s\n", instance ? instance : "", (int)status,
           category ? category : "", message ? message : "");
    fflush(stdout);
}

static void *resolve(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "symbol %s not found: %s\n", name, dlerror());
        exit(3);
    }
    return f;
}

#define CHECK(call, what)                                                \
    do {                                                                 \
        fmi2Status s_ = (call);                                          \
        if (s_ != fmi2OK) {                                              \
            fprintf(stderr, "%s returned status %d\n", what, (int)s_);   \
            return 4;                                                    \
        }                                                                \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 5) {
        fprintf(stderr, "usage: %s LIBRARY GUID RESOURCE_URI VR [STEPS [H]]\n", argv[0]);
        return 2;
    }
    const char *library = argv[1], *guid = argv[2], *resources = argv[3];
    fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[4], NULL, 10);
    int steps = argc > 5 ? atoi(argv[5]) : 100;
    double h = argc > 6 ? atof(argv[6]) : 0.01;

    void *lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 3;
    }
    Instantiate_t instantiate = (Instantiate_t)resolve(lib, "fmi2Instantiate");
    SetupExperiment_t setup = (SetupExperiment_t)resolve(lib, "fmi2SetupExperiment");
    Component_t enter_init = (Component_t)resolve(lib, "fmi2EnterInitializationMode");
    Component_t exit_init = (Component_t)resolve(lib, "fmi2ExitInitializationMode");
    DoStep_t do_step = (DoStep_t)resolve(lib, "fmi2DoStep");
    GetReal_t get_real = (GetReal_t)resolve(lib, "fmi2GetReal");
    Component_t terminate = (Component_t)resolve(lib, "fmi2Terminate");
    FreeInstance_t free_instance = (FreeInstance_t)resolve(lib, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("c_host", fmi2CoSimulation, guid, resources, &callbacks, 0, 1);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 4;
    }
    CHECK(setup(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
    CHECK(enter_init(c), "fmi2EnterInitializationMode");
    CHECK(exit_init(c), "fmi2ExitInitializationMode");
    double value;
    CHECK(get_real(c, &vr, 1, &value), "fmi2GetReal");
    printf("start %.17g\n", value);
    for (int k = 0; k < steps; k++) {
        CHECK(do_step(c, k * h, h, 1), "fmi2DoStep");
    }
    CHECK(get_real(c, &vr, 1, &value), "fmi2GetReal");
    printf("end %.17g\n", value);
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    printf("done\n");
    fflush(stdout);
    return 0;
}
