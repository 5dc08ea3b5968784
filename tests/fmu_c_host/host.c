/* A small FMI 2.0 co-simulation host in C: how a C/C++ tool drives the project's FMUs.
 *
 * It loads FMU binaries with dlopen (RTLD_LOCAL, as C/C++ tools do) and nothing else: no
 * libpython, no Python environment. Three modes:
 *
 *   host run PLAN
 *       a closed loop of several FMUs described by the plan file PLAN (below), stepped at a
 *       fixed communication step, Gauss-Seidel or Jacobi, each unit from the main thread or
 *       from a worker thread of its own (as libcosim does); writes a CSV of every recorded
 *       output after every step and prints "stepping_seconds S" (the loop alone) and
 *       "in_fmi_seconds S" (the time inside the FMI calls, without the hand-over to workers).
 *   host instantiate LIBRARY GUID RESOURCE_URI [badstring VR] [steps N]
 *       one instance through a failure path: prints "instance NULL" or "instance ok", then
 *       optionally fmi2SetString with invalid UTF-8 ("setstring status S") and N steps
 *       ("dostep status S").
 *   host calls LIBRARY GUID RESOURCE_URI N VR,VR,...
 *       the cost of one call: N fmi2GetReal of one value (cycling through the VRs, as tools
 *       that read variable by variable do), of all the VRs at once, and fmi2DoStep; prints
 *       microseconds per call.
 *   host cycles LIBRARY GUID RESOURCE_URI N WARMUP
 *       N instantiate / initialize / step / terminate / free cycles; prints the resident
 *       memory after WARMUP cycles and at the end ("rss_kb A B", "bytes_per_cycle X").
 *
 * Every log message is printed as "log [instance] status=S category=C: message"; a message
 * with a NULL instance name or category prints "BADLOG" (an FMU must give both).
 *
 * Plan lines (tab-separated):
 *   step H | steps N | coupling gs|jacobi | threads 0|1 | csv PATH
 *   unit NAME LIBRARY GUID RESOURCE_URI
 *   real|integer|boolean|string UNIT VR VALUE     start value, set in initialization mode
 *   output UNIT VR                                recorded, and the source of links
 *   link SRC_UNIT SRC_VR DST_UNIT DST_VR          an output feeding an input (at
 *                                                 initialization too, if SRC comes first)
 *   schedule UNIT VR T VALUE                      piecewise-constant input, set on change
 *   tstate                                        check each calling thread keeps one Python
 *                                                 thread state ("tstate UNIT FIRST LAST")
 */
#include "host_common.h"
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef const char *fmi2String;
typedef int fmi2Boolean;
typedef int fmi2Integer;
typedef double fmi2Real;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    fmi2Component (*instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                 const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
    fmi2Status (*setup)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
    fmi2Status (*enter_init)(fmi2Component);
    fmi2Status (*exit_init)(fmi2Component);
    fmi2Status (*do_step)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
    fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
    fmi2Status (*set_integer)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Integer[]);
    fmi2Status (*set_boolean)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[]);
    fmi2Status (*set_string)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[]);
    fmi2Status (*terminate)(fmi2Component);
    void (*free_instance)(fmi2Component);
} Api;

static pthread_mutex_t log_lock = PTHREAD_MUTEX_INITIALIZER;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    char text[8192];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "(NULL message)", ap);
    va_end(ap);
    pthread_mutex_lock(&log_lock);
    if (instance == NULL || category == NULL) printf("BADLOG ");
    printf("log [%s] status=%d category=%s: %s\n", instance ? instance : "(NULL)", (int)status,
           category ? category : "(NULL)", text);
    fflush(stdout);
    pthread_mutex_unlock(&log_lock);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void die(int code, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    exit(code);
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) die(3, "symbol %s not found: %s", name, dlerror());
    return f;
}

static void load(const char *library, Api *api) {
    void *lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die(3, "dlopen failed: %s", dlerror());
    api->instantiate = sym(lib, "fmi2Instantiate");
    api->setup = sym(lib, "fmi2SetupExperiment");
    api->enter_init = sym(lib, "fmi2EnterInitializationMode");
    api->exit_init = sym(lib, "fmi2ExitInitializationMode");
    api->do_step = sym(lib, "fmi2DoStep");
    api->get_real = sym(lib, "fmi2GetReal");
    api->set_real = sym(lib, "fmi2SetReal");
    api->set_integer = sym(lib, "fmi2SetInteger");
    api->set_boolean = sym(lib, "fmi2SetBoolean");
    api->set_string = sym(lib, "fmi2SetString");
    api->terminate = sym(lib, "fmi2Terminate");
    api->free_instance = sym(lib, "fmi2FreeInstance");
}

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

/* ------------------------------------------------------------------ run ------------- */

#define MAXU 8
#define MAXV 256

typedef struct { int kind; fmi2ValueReference vr; char *value; } Start;
typedef struct { fmi2ValueReference vr; int src; } Input;       /* src: index into latest[] */
typedef struct { fmi2ValueReference vr; double t[64], v[64]; int n; double last; int set; } Sched;

typedef struct Unit {
    char name[64], library[4096], guid[128], uri[4096];
    Api api;
    fmi2Component c;
    Start starts[MAXV];
    int n_starts;
    fmi2ValueReference out_vr[MAXV];
    int n_out, first;                 /* outputs are latest[first .. first + n_out) */
    Input in[MAXV];
    int n_in;
    fmi2ValueReference in_vr[MAXV];
    double in_buf[MAXV];
    Sched sched[16];
    int n_sched;
    /* worker thread */
    pthread_t thread;
    pthread_mutex_t m;
    pthread_cond_t cv;
    int job, done, quit;
    double t, h;
    const double *source;             /* the values inputs are taken from for this job */
    long long tstate_first, tstate_last;
    int check_tstate;
    double in_fmi;                    /* seconds spent in this unit's FMI calls while stepping */
    fmi2Status status;
    const char *failed;
} Unit;

static Unit units[MAXU];
static int n_units;
static double latest[MAXU * MAXV];
static int n_latest;
static double h_step = 0.01;
static long n_steps = 100;
static int jacobi = 0, threaded = 0, check_tstate = 0;
static char csv_path[4096];

enum { JOB_INIT = 1, JOB_SET, JOB_STEP, JOB_GET, JOB_SETSTEPGET, JOB_END };

static int unit_index(const char *name) {
    for (int i = 0; i < n_units; i++)
        if (strcmp(units[i].name, name) == 0) return i;
    die(2, "plan: unknown unit %s", name);
    return -1;
}

static int out_index(int u, fmi2ValueReference vr) {
    for (int i = 0; i < units[u].n_out; i++)
        if (units[u].out_vr[i] == vr) return units[u].first + i;
    die(2, "plan: unit %s has no recorded output %u", units[u].name, vr);
    return -1;
}

static void check(Unit *u, fmi2Status s, const char *what) {
    if (s > fmi2Warning) {
        u->status = s;
        u->failed = what;
    }
}

static void set_inputs(Unit *u, const double *source) {
    if (u->n_in == 0) return;
    for (int i = 0; i < u->n_in; i++) u->in_buf[i] = source[u->in[i].src];
    check(u, u->api.set_real(u->c, u->in_vr, (size_t)u->n_in, u->in_buf), "fmi2SetReal");
}

static void get_outputs(Unit *u) {
    check(u, u->api.get_real(u->c, u->out_vr, (size_t)u->n_out, latest + u->first), "fmi2GetReal");
}

static void apply_starts(Unit *u) {
    for (int i = 0; i < u->n_starts; i++) {
        Start *s = &u->starts[i];
        fmi2Status st;
        if (s->kind == 'r') { double v = strtod(s->value, NULL); st = u->api.set_real(u->c, &s->vr, 1, &v); }
        else if (s->kind == 'i') { int v = atoi(s->value); st = u->api.set_integer(u->c, &s->vr, 1, &v); }
        else if (s->kind == 'b') { int v = atoi(s->value) != 0; st = u->api.set_boolean(u->c, &s->vr, 1, &v); }
        else { fmi2String v = s->value; st = u->api.set_string(u->c, &s->vr, 1, &v); }
        check(u, st, "a start value");
    }
}

static void init_unit(Unit *u, int index) {
    u->c = u->api.instantiate(u->name, fmi2CoSimulation, u->guid, u->uri, &callbacks, 0, 1);
    if (u->c == NULL) {
        u->status = fmi2Fatal;
        u->failed = "fmi2Instantiate";
        return;
    }
    if (u->check_tstate) u->tstate_first = python_thread_state_id();
    check(u, u->api.setup(u->c, 0, 0.0, 0.0, 1, h_step * (double)n_steps), "fmi2SetupExperiment");
    check(u, u->api.enter_init(u->c), "fmi2EnterInitializationMode");
    apply_starts(u);
    for (int i = 0; i < u->n_sched; i++) {       /* the schedule's value at t = 0 */
        Sched *s = &u->sched[i];
        double v = s->v[0];
        for (int k = 0; k < s->n && 1e-12 >= s->t[k]; k++) v = s->v[k];
        check(u, u->api.set_real(u->c, &s->vr, 1, &v), "a schedule's start value");
    }
    for (int i = 0; i < u->n_in; i++) {           /* inputs fed by units initialized before */
        int src_unit = -1;
        for (int k = 0; k < n_units; k++)
            if (u->in[i].src >= units[k].first && u->in[i].src < units[k].first + units[k].n_out) src_unit = k;
        if (src_unit >= 0 && src_unit < index)
            check(u, u->api.set_real(u->c, &u->in_vr[i], 1, &latest[u->in[i].src]), "an initial input");
    }
    check(u, u->api.exit_init(u->c), "fmi2ExitInitializationMode");
    get_outputs(u);
}

static void set_schedules(Unit *u, double t) {
    for (int i = 0; i < u->n_sched; i++) {
        Sched *s = &u->sched[i];
        double v = s->v[0];
        for (int k = 0; k < s->n && t + 1e-12 >= s->t[k]; k++) v = s->v[k];
        if (!s->set || v != s->last) {
            check(u, u->api.set_real(u->c, &s->vr, 1, &v), "a scheduled input");
            s->last = v;
            s->set = 1;
        }
    }
}

static void do_job(Unit *u, int job) {
    double t_start = now();
    switch (job) {
    case JOB_INIT: init_unit(u, (int)(u - units)); break;
    case JOB_SET: set_schedules(u, u->t); set_inputs(u, u->source); break;
    case JOB_STEP: check(u, u->api.do_step(u->c, u->t, u->h, 1), "fmi2DoStep"); break;
    case JOB_GET: get_outputs(u); break;
    case JOB_SETSTEPGET:
        set_schedules(u, u->t);
        set_inputs(u, u->source);
        check(u, u->api.do_step(u->c, u->t, u->h, 1), "fmi2DoStep");
        get_outputs(u);
        break;
    case JOB_END:
        if (u->check_tstate) u->tstate_last = python_thread_state_id();
        if (u->c) {
            u->api.terminate(u->c);
            u->api.free_instance(u->c);
        }
        break;
    }
    if (job >= JOB_SET && job <= JOB_SETSTEPGET) u->in_fmi += now() - t_start;
}

static void *worker(void *arg) {
    Unit *u = arg;
    pthread_mutex_lock(&u->m);
    for (;;) {
        while (u->job == 0 && !u->quit) pthread_cond_wait(&u->cv, &u->m);
        if (u->quit) break;
        int job = u->job;
        pthread_mutex_unlock(&u->m);
        do_job(u, job);
        pthread_mutex_lock(&u->m);
        u->job = 0;
        u->done = 1;
        pthread_cond_broadcast(&u->cv);
    }
    pthread_mutex_unlock(&u->m);
    return NULL;
}

static void post(Unit *u, int job) {
    if (!threaded) {
        do_job(u, job);
        return;
    }
    pthread_mutex_lock(&u->m);
    u->job = job;
    u->done = 0;
    pthread_cond_broadcast(&u->cv);
    pthread_mutex_unlock(&u->m);
}

static void wait_done(Unit *u) {
    if (!threaded) return;
    pthread_mutex_lock(&u->m);
    while (!u->done) pthread_cond_wait(&u->cv, &u->m);
    pthread_mutex_unlock(&u->m);
}

static void run_all(int job, int together) {
    for (int i = 0; i < n_units; i++) {
        post(&units[i], job);
        if (!together) wait_done(&units[i]);
    }
    if (together)
        for (int i = 0; i < n_units; i++) wait_done(&units[i]);
}

static void fail_if_any(double t) {
    for (int i = 0; i < n_units; i++)
        if (units[i].status > fmi2Warning)
            die(4, "%s: %s returned status %d at t = %g", units[i].name, units[i].failed, (int)units[i].status, t);
}

static char *field(char **p) {
    char *s = *p;
    if (s == NULL) return NULL;
    char *tab = strchr(s, '\t');
    if (tab) { *tab = '\0'; *p = tab + 1; } else *p = NULL;
    return s;
}

static void read_plan(const char *path) {
    FILE *f = fopen(path, "r");
    if (!f) die(2, "cannot open plan %s", path);
    char line[16384];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        if (!line[0] || line[0] == '#') continue;
        char *p = line, *key = field(&p);
        if (strcmp(key, "step") == 0) h_step = strtod(field(&p), NULL);
        else if (strcmp(key, "steps") == 0) n_steps = strtol(field(&p), NULL, 10);
        else if (strcmp(key, "coupling") == 0) jacobi = strcmp(field(&p), "jacobi") == 0;
        else if (strcmp(key, "threads") == 0) threaded = atoi(field(&p));
        else if (strcmp(key, "csv") == 0) snprintf(csv_path, sizeof csv_path, "%s", field(&p));
        else if (strcmp(key, "tstate") == 0) check_tstate = 1;
        else if (strcmp(key, "unit") == 0) {
            if (n_units == MAXU) die(2, "plan: too many units");
            Unit *u = &units[n_units++];
            snprintf(u->name, sizeof u->name, "%s", field(&p));
            snprintf(u->library, sizeof u->library, "%s", field(&p));
            snprintf(u->guid, sizeof u->guid, "%s", field(&p));
            snprintf(u->uri, sizeof u->uri, "%s", field(&p));
        } else if (strcmp(key, "real") == 0 || strcmp(key, "integer") == 0 || strcmp(key, "boolean") == 0 ||
                   strcmp(key, "string") == 0) {
            Unit *u = &units[unit_index(field(&p))];
            Start *s = &u->starts[u->n_starts++];
            s->kind = key[0];
            s->vr = (fmi2ValueReference)strtoul(field(&p), NULL, 10);
            char *v = field(&p);
            s->value = strdup(v ? v : "");
        } else if (strcmp(key, "output") == 0) {
            Unit *u = &units[unit_index(field(&p))];
            u->out_vr[u->n_out++] = (fmi2ValueReference)strtoul(field(&p), NULL, 10);
        } else if (strcmp(key, "link") == 0) {
            int su = unit_index(field(&p));
            fmi2ValueReference svr = (fmi2ValueReference)strtoul(field(&p), NULL, 10);
            Unit *d = &units[unit_index(field(&p))];
            d->in_vr[d->n_in] = (fmi2ValueReference)strtoul(field(&p), NULL, 10);
            d->in[d->n_in].src = -1 - su;   /* source unit and vr: resolved once every output is known */
            d->in[d->n_in].vr = svr;
            d->n_in++;
        } else if (strcmp(key, "schedule") == 0) {
            Unit *u = &units[unit_index(field(&p))];
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(field(&p), NULL, 10);
            double t = strtod(field(&p), NULL), v = strtod(field(&p), NULL);
            Sched *s = NULL;
            for (int i = 0; i < u->n_sched; i++) if (u->sched[i].vr == vr) s = &u->sched[i];
            if (s == NULL) { s = &u->sched[u->n_sched++]; s->vr = vr; }
            s->t[s->n] = t;
            s->v[s->n++] = v;
        } else die(2, "plan: unknown line '%s'", key);
    }
    fclose(f);
    for (int i = 0; i < n_units; i++) {
        units[i].first = n_latest;
        n_latest += units[i].n_out;
    }
    for (int i = 0; i < n_units; i++)
        for (int k = 0; k < units[i].n_in; k++) {
            Input *in = &units[i].in[k];
            in->src = out_index(-1 - in->src, in->vr);
            in->vr = units[i].in_vr[k];
        }
}

static int cmd_run(const char *plan) {
    read_plan(plan);
    for (int i = 0; i < n_units; i++) {
        load(units[i].library, &units[i].api);
        units[i].check_tstate = check_tstate;
        pthread_mutex_init(&units[i].m, NULL);
        pthread_cond_init(&units[i].cv, NULL);
        if (threaded) pthread_create(&units[i].thread, NULL, worker, &units[i]);
    }
    run_all(JOB_INIT, 0);                     /* one after the other, in the plan's order */
    fail_if_any(0.0);
    FILE *csv = csv_path[0] ? fopen(csv_path, "w") : NULL;
    if (csv) {
        fprintf(csv, "time");
        for (int i = 0; i < n_units; i++)
            for (int k = 0; k < units[i].n_out; k++) fprintf(csv, ",%s.%u", units[i].name, units[i].out_vr[k]);
        fprintf(csv, "\n0");
        for (int j = 0; j < n_latest; j++) fprintf(csv, ",%.17g", latest[j]);
        fprintf(csv, "\n");
    }
    double *record = csv ? malloc(sizeof(double) * (size_t)n_latest * (size_t)(n_steps + 1)) : NULL;
    double snapshot[MAXU * MAXV];
    double t0 = now();
    for (long k = 0; k < n_steps; k++) {
        double t = (double)k * h_step;
        for (int i = 0; i < n_units; i++) { units[i].t = t; units[i].h = h_step; }
        if (jacobi) {
            memcpy(snapshot, latest, sizeof(double) * (size_t)n_latest);
            for (int i = 0; i < n_units; i++) units[i].source = snapshot;
            run_all(JOB_SET, 1);
            run_all(JOB_STEP, 1);
            run_all(JOB_GET, 1);
        } else {
            for (int i = 0; i < n_units; i++) units[i].source = latest;
            run_all(JOB_SETSTEPGET, 0);
        }
        fail_if_any(t);
        if (record) memcpy(record + (size_t)k * (size_t)n_latest, latest, sizeof(double) * (size_t)n_latest);
    }
    double elapsed = now() - t0;
    run_all(JOB_END, 0);
    if (csv) {
        for (long k = 0; k < n_steps; k++) {
            fprintf(csv, "%.17g", (double)(k + 1) * h_step);
            for (int j = 0; j < n_latest; j++) fprintf(csv, ",%.17g", record[(size_t)k * (size_t)n_latest + (size_t)j]);
            fprintf(csv, "\n");
        }
        fclose(csv);
    }
    free(record);
    if (check_tstate)
        for (int i = 0; i < n_units; i++)
            printf("tstate %s %lld %lld\n", units[i].name, units[i].tstate_first, units[i].tstate_last);
    double in_fmi = 0.0;
    for (int i = 0; i < n_units; i++) in_fmi += units[i].in_fmi;
    printf("stepping_seconds %.6f\n", elapsed);
    printf("in_fmi_seconds %.6f\n", in_fmi);
    printf("done\n");
    if (threaded)
        for (int i = 0; i < n_units; i++) {
            pthread_mutex_lock(&units[i].m);
            units[i].quit = 1;
            pthread_cond_broadcast(&units[i].cv);
            pthread_mutex_unlock(&units[i].m);
            pthread_join(units[i].thread, NULL);
        }
    return 0;
}

/* ------------------------------------------------------------------ failure paths ---- */

static int cmd_instantiate(int argc, char **argv) {
    Api api;
    load(argv[0], &api);
    fmi2ValueReference bad_vr = 0;
    int badstring = 0, steps = 0;
    for (int i = 3; i + 1 < argc; i += 2) {
        if (strcmp(argv[i], "badstring") == 0) { badstring = 1; bad_vr = (fmi2ValueReference)atoi(argv[i + 1]); }
        else if (strcmp(argv[i], "steps") == 0) steps = atoi(argv[i + 1]);
    }
    fmi2Component c = api.instantiate("probe", fmi2CoSimulation, argv[1], argv[2], &callbacks, 0, 0);
    printf("instance %s\n", c ? "ok" : "NULL");
    fflush(stdout);
    if (!c) return 0;
    printf("setup status %d\n", (int)api.setup(c, 0, 0.0, 0.0, 0, 0.0));
    printf("enter status %d\n", (int)api.enter_init(c));
    printf("exit status %d\n", (int)api.exit_init(c));
    if (badstring) {
        fmi2String v = "caf\xe9 \xff";
        printf("setstring status %d\n", (int)api.set_string(c, &bad_vr, 1, &v));
    }
    for (int k = 0; k < steps; k++) {
        fmi2Status s = api.do_step(c, 0.01 * k, 0.01, 1);
        if (k == steps - 1 || s != fmi2OK) {
            printf("dostep status %d\n", (int)s);
            if (s != fmi2OK) break;
        }
    }
    api.terminate(c);
    api.free_instance(c);
    printf("done\n");
    return 0;
}

static int cmd_cycles(int argc, char **argv) {
    if (argc < 5) die(2, "usage: host cycles LIBRARY GUID URI N WARMUP");
    Api api;
    load(argv[0], &api);
    long n = atol(argv[3]), warmup = atol(argv[4]);
    long before = 0;
    for (long k = 0; k < n + warmup; k++) {
        if (k == warmup) before = rss_kb();
        fmi2Component c = api.instantiate("cycle", fmi2CoSimulation, argv[1], argv[2], &callbacks, 0, 0);
        if (!c) die(4, "fmi2Instantiate failed at cycle %ld", k);
        if (api.setup(c, 0, 0.0, 0.0, 0, 0.0) > fmi2Warning || api.enter_init(c) > fmi2Warning ||
            api.exit_init(c) > fmi2Warning || api.do_step(c, 0.0, 0.01, 1) > fmi2Warning)
            die(4, "an FMI call failed at cycle %ld", k);
        api.terminate(c);
        api.free_instance(c);
    }
    long after = rss_kb();
    printf("rss_kb %ld %ld\n", before, after);
    printf("bytes_per_cycle %.1f\n", 1024.0 * (double)(after - before) / (double)n);
    return 0;
}

/* ------------------------------------------------------------------ call cost --------- */

static int cmd_calls(int argc, char **argv) {
    if (argc < 5) die(2, "usage: host calls LIBRARY GUID URI N VR[,VR...]");
    Api api;
    load(argv[0], &api);
    long n = atol(argv[3]);
    fmi2ValueReference vrs[MAXV];
    int nv = 0;
    for (char *tok = strtok(argv[4], ","); tok && nv < MAXV; tok = strtok(NULL, ",")) vrs[nv++] = (fmi2ValueReference)atoi(tok);
    fmi2Component c = api.instantiate("calls", fmi2CoSimulation, argv[1], argv[2], &callbacks, 0, 0);
    if (!c) die(4, "fmi2Instantiate failed");
    api.setup(c, 0, 0.0, 0.0, 0, 0.0);
    api.enter_init(c);
    api.exit_init(c);
    double v[MAXV];
    double t0 = now();
    for (long k = 0; k < n; k++) api.get_real(c, &vrs[k % nv], 1, v);
    double t1 = now();
    for (long k = 0; k < n; k++) api.get_real(c, vrs, (size_t)nv, v);
    double t2 = now();
    double t3 = now();
    for (long k = 0; k < n; k++) api.do_step(c, 0.01 * k, 0.01, 1);
    double t4 = now();
    (void)t3;
    printf("getreal_1_us %.3f\ngetreal_%d_us %.3f\ndostep_us %.3f\n", 1e6 * (t1 - t0) / n, nv,
           1e6 * (t2 - t1) / n, 1e6 * (t4 - t2) / n);
    api.terminate(c);
    api.free_instance(c);
    return 0;
}

int main(int argc, char **argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc >= 3 && strcmp(argv[1], "run") == 0) return cmd_run(argv[2]);
    if (argc >= 5 && strcmp(argv[1], "instantiate") == 0) return cmd_instantiate(argc - 2, argv + 2);
    if (argc >= 4 && strcmp(argv[1], "cycles") == 0) return cmd_cycles(argc - 2, argv + 2);
    if (argc >= 4 && strcmp(argv[1], "calls") == 0) return cmd_calls(argc - 2, argv + 2);
    fprintf(stderr, "usage: host run PLAN | host instantiate LIBRARY GUID URI [badstring VR] [steps N] | "
                    "host cycles LIBRARY GUID URI N WARMUP\n");
    return 2;
}
