/*
 * host3.c - a minimal FMI 3.0 co-simulation host in C, as C/C++ tools are: it dlopens an FMU's
 * binary, links no libpython and prepares no Python environment.
 *
 *   host3 LIBRARY INSTANTIATION_TOKEN RESOURCE_PATH [thread] < SCRIPT
 *
 * With "thread" the script runs on a worker thread the host starts (as libcosim steps each
 * unit on a C++ worker thread), not on the main thread.
 *
 * SCRIPT, one command a line (value references and values as numbers):
 *   instantiate NAME             fmi3InstantiateCoSimulation (prints "instance null" on NULL)
 *   init START STOP              fmi3EnterInitializationMode with a start and stop time
 *   exit                         fmi3ExitInitializationMode
 *   setf VR VALUE | seti VR VALUE | setl VR VALUE | setb VR 0|1
 *                                fmi3SetFloat64 / SetInt32 / SetInt64 / SetBoolean, one value
 *   getf VR... | geti VR... | getl VR... | getb VR...
 *                                one batched get; prints "get KIND VR VALUE" per value
 *   step T H                     fmi3DoStep (prints "step T LAST_SUCCESSFUL_TIME" on OK)
 *   save                         fmi3GetFMUState, serialize, free: the bytes are kept
 *   restore                      fmi3DeserializeFMUState of the kept bytes, SetFMUState, free
 *   corrupt                      flip a byte of the kept bytes
 *   reset | terminate | free
 *   tstate                       the id of this thread's Python thread state ("tstate ID")
 *   cycles N WARMUP              N instantiate / initialize / step / terminate / free cycles
 *                                after WARMUP ones; prints the resident memory before and after
 *                                ("rss_kb A B", "bytes_per_cycle X")
 * Every status other than fmi3OK prints "status COMMAND STATUS"; every log message
 * "log STATUS CATEGORY MESSAGE".
 */
#include "host_common.h"
#include <dlfcn.h>
#include <pthread.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi3Instance;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef int fmi3Status;
typedef void (*Logger)(void *, fmi3Status, const char *, const char *);

static void logger(void *env, fmi3Status status, const char *category, const char *message) {
    (void)env;
    printf("log %d %s %s\n", status, category ? category : "(null)", message ? message : "(null)");
    fflush(stdout);
}

static void *lib;

static void *sym(const char *name) {
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "missing %s\n", name);
        exit(3);
    }
    return f;
}

#define CHECK(cmd, call) do { fmi3Status s_ = (call); if (s_ != 0) printf("status %s %d\n", cmd, s_); } while (0)

static char **args;
static int script(void);

static void *worker(void *rc) {
    *(int *)rc = script();
    return NULL;
}

int main(int argc, char **argv) {
    if (argc != 4 && !(argc == 5 && strcmp(argv[4], "thread") == 0)) {
        fprintf(stderr, "usage: host3 LIBRARY TOKEN RESOURCE_PATH [thread] < SCRIPT\n");
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 3;
    }
    args = argv;
    if (argc == 4) return script();
    pthread_t t;
    int rc = 1;
    if (pthread_create(&t, NULL, worker, &rc) != 0 || pthread_join(t, NULL) != 0) {
        fprintf(stderr, "pthread: failed\n");
        return 3;
    }
    return rc;
}

static int script(void) {
    char **argv = args;
    fmi3Instance (*instantiate)(const char *, const char *, const char *, bool, bool, bool, bool,
                                const fmi3ValueReference *, size_t, void *, Logger, void *) =
        sym("fmi3InstantiateCoSimulation");
    fmi3Status (*enter_init)(fmi3Instance, bool, double, double, bool, double) = sym("fmi3EnterInitializationMode");
    fmi3Status (*exit_init)(fmi3Instance) = sym("fmi3ExitInitializationMode");
    fmi3Status (*set_f)(fmi3Instance, const fmi3ValueReference *, size_t, const double *, size_t) = sym("fmi3SetFloat64");
    fmi3Status (*set_i)(fmi3Instance, const fmi3ValueReference *, size_t, const int32_t *, size_t) = sym("fmi3SetInt32");
    fmi3Status (*set_l)(fmi3Instance, const fmi3ValueReference *, size_t, const int64_t *, size_t) = sym("fmi3SetInt64");
    fmi3Status (*set_b)(fmi3Instance, const fmi3ValueReference *, size_t, const bool *, size_t) = sym("fmi3SetBoolean");
    fmi3Status (*get_f)(fmi3Instance, const fmi3ValueReference *, size_t, double *, size_t) = sym("fmi3GetFloat64");
    fmi3Status (*get_i)(fmi3Instance, const fmi3ValueReference *, size_t, int32_t *, size_t) = sym("fmi3GetInt32");
    fmi3Status (*get_l)(fmi3Instance, const fmi3ValueReference *, size_t, int64_t *, size_t) = sym("fmi3GetInt64");
    fmi3Status (*get_b)(fmi3Instance, const fmi3ValueReference *, size_t, bool *, size_t) = sym("fmi3GetBoolean");
    fmi3Status (*do_step)(fmi3Instance, double, double, bool, bool *, bool *, bool *, double *) = sym("fmi3DoStep");
    fmi3Status (*get_state)(fmi3Instance, fmi3FMUState *) = sym("fmi3GetFMUState");
    fmi3Status (*set_state)(fmi3Instance, fmi3FMUState) = sym("fmi3SetFMUState");
    fmi3Status (*free_state)(fmi3Instance, fmi3FMUState *) = sym("fmi3FreeFMUState");
    fmi3Status (*state_size)(fmi3Instance, fmi3FMUState, size_t *) = sym("fmi3SerializedFMUStateSize");
    fmi3Status (*serialize)(fmi3Instance, fmi3FMUState, uint8_t *, size_t) = sym("fmi3SerializeFMUState");
    fmi3Status (*deserialize)(fmi3Instance, const uint8_t *, size_t, fmi3FMUState *) = sym("fmi3DeserializeFMUState");
    fmi3Status (*reset)(fmi3Instance) = sym("fmi3Reset");
    fmi3Status (*terminate)(fmi3Instance) = sym("fmi3Terminate");
    void (*free_instance)(fmi3Instance) = sym("fmi3FreeInstance");

    fmi3Instance c = NULL;
    uint8_t *saved = NULL;
    size_t saved_n = 0;
    char line[4096];
    while (fgets(line, sizeof line, stdin)) {
        char cmd[32] = "";
        int used = 0;
        if (sscanf(line, "%31s %n", cmd, &used) < 1) continue;
        char *rest = line + used;
        if (strcmp(cmd, "instantiate") == 0) {
            char name[256] = "";
            sscanf(rest, "%255s", name);
            c = instantiate(name, argv[2], argv[3], false, true, false, false, NULL, 0, NULL, logger, NULL);
            if (c == NULL) printf("instance null\n");
        } else if (strcmp(cmd, "init") == 0) {
            double t0, t1;
            sscanf(rest, "%lf %lf", &t0, &t1);
            CHECK(cmd, enter_init(c, false, 0.0, t0, true, t1));
        } else if (strcmp(cmd, "exit") == 0) {
            CHECK(cmd, exit_init(c));
        } else if (strncmp(cmd, "set", 3) == 0 && strlen(cmd) == 4) {
            fmi3ValueReference vr;
            double v;
            sscanf(rest, "%u %lf", &vr, &v);
            if (cmd[3] == 'f') CHECK(cmd, set_f(c, &vr, 1, &v, 1));
            else if (cmd[3] == 'i') { int32_t x = (int32_t)v; CHECK(cmd, set_i(c, &vr, 1, &x, 1)); }
            else if (cmd[3] == 'l') { int64_t x = (int64_t)v; CHECK(cmd, set_l(c, &vr, 1, &x, 1)); }
            else if (cmd[3] == 'b') { bool x = v != 0.0; CHECK(cmd, set_b(c, &vr, 1, &x, 1)); }
        } else if (strncmp(cmd, "get", 3) == 0 && strlen(cmd) == 4) {
            fmi3ValueReference vr[256];
            size_t n = 0;
            for (char *tok = strtok(rest, " \t\r\n"); tok && n < 256; tok = strtok(NULL, " \t\r\n"))
                vr[n++] = (fmi3ValueReference)strtoul(tok, NULL, 10);
            double f[256];
            int32_t i[256];
            int64_t l[256];
            bool b[256];
            fmi3Status s = cmd[3] == 'f' ? get_f(c, vr, n, f, n) : cmd[3] == 'i' ? get_i(c, vr, n, i, n)
                         : cmd[3] == 'l' ? get_l(c, vr, n, l, n) : get_b(c, vr, n, b, n);
            if (s != 0) printf("status %s %d\n", cmd, s);
            else
                for (size_t k = 0; k < n; k++) {
                    if (cmd[3] == 'f') printf("get f %u %.17g\n", vr[k], f[k]);
                    else if (cmd[3] == 'i') printf("get i %u %d\n", vr[k], i[k]);
                    else if (cmd[3] == 'l') printf("get l %u %lld\n", vr[k], (long long)l[k]);
                    else printf("get b %u %d\n", vr[k], b[k] ? 1 : 0);
                }
        } else if (strcmp(cmd, "step") == 0) {
            double t, h, last = -1.0;
            bool event = true, term = true, early = true;
            sscanf(rest, "%lf %lf", &t, &h);
            fmi3Status s = do_step(c, t, h, true, &event, &term, &early, &last);
            if (s != 0) printf("status step %d\n", s);
            if (event || term || early) printf("flags %d %d %d\n", event, term, early);
            if (s == 0) printf("step %.17g %.17g\n", t, last);
        } else if (strcmp(cmd, "save") == 0) {
            fmi3FMUState st = NULL;
            CHECK(cmd, get_state(c, &st));
            free(saved);
            saved_n = 0;
            CHECK(cmd, state_size(c, st, &saved_n));
            saved = malloc(saved_n ? saved_n : 1);
            CHECK(cmd, serialize(c, st, saved, saved_n));
            CHECK(cmd, free_state(c, &st));
            printf("saved %zu\n", saved_n);
        } else if (strcmp(cmd, "corrupt") == 0) {
            if (saved_n > 60) saved[saved_n / 2] ^= 0x5A;
        } else if (strcmp(cmd, "restore") == 0) {
            fmi3FMUState st = NULL;
            fmi3Status s = deserialize(c, saved, saved_n, &st);
            if (s != 0) printf("status restore %d\n", s);
            else {
                CHECK(cmd, set_state(c, st));
                CHECK(cmd, free_state(c, &st));
            }
        } else if (strcmp(cmd, "reset") == 0) {
            CHECK(cmd, reset(c));
        } else if (strcmp(cmd, "terminate") == 0) {
            CHECK(cmd, terminate(c));
        } else if (strcmp(cmd, "free") == 0) {
            free_instance(c);
            c = NULL;
        } else if (strcmp(cmd, "tstate") == 0) {
            printf("tstate %lld\n", python_thread_state_id());
        } else if (strcmp(cmd, "cycles") == 0) {
            long n = 0, warmup = 0, before = 0;
            sscanf(rest, "%ld %ld", &n, &warmup);
            for (long k = 0; k < n + warmup; k++) {
                if (k == warmup) before = rss_kb();
                bool event, term, early;
                double last;
                fmi3Instance x = instantiate("cycle", argv[2], argv[3], false, false, false, false, NULL, 0,
                                             NULL, logger, NULL);
                if (x == NULL || enter_init(x, false, 0.0, 0.0, false, 0.0) != 0 || exit_init(x) != 0
                        || do_step(x, 0.0, 0.01, true, &event, &term, &early, &last) != 0) {
                    printf("cycle %ld failed\n", k);
                    return 4;
                }
                terminate(x);
                free_instance(x);
            }
            long after = rss_kb();
            printf("rss_kb %ld %ld\n", before, after);
            printf("bytes_per_cycle %.1f\n", 1024.0 * (double)(after - before) / (double)(n ? n : 1));
        } else {
            fprintf(stderr, "unknown command %s\n", cmd);
            return 2;
        }
        fflush(stdout);
    }
    free(saved);
    return 0;
}
