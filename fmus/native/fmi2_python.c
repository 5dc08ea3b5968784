/*
 * fmi2_python.c - the FMI 2.0 co-simulation binary of the project's Python FMUs.
 *
 * It replaces pythonfmu's export library (binaries/linux64/<modelIdentifier>.so) and speaks
 * the same Python protocol to the slave class (pythonfmu.Fmi2Slave: get_real, set_real,
 * do_step, _get_fmu_state, ...), so the FMUs' Python code is unchanged. What it adds:
 *
 *  - The interpreter. The binary links no libpython; every Python C-API function is looked
 *    up at run time. In a process that already runs Python (fmpy, a Python master, a C++
 *    master driven from Python) that interpreter is used, whatever its version (>= 3.10),
 *    shared or statically linked. In a process without one the binary starts one itself,
 *    chosen in this order: the interpreter named by PARAFOIL_COSIM_FMU_PYTHON; the one named
 *    in resources/python.txt; the one the FMU was built with (resources/python-built-with.txt);
 *    a python3 on PATH. Each candidate is first run as a subprocess with
 *    resources/python-probe.py (version, shared libpython, the modules the FMU needs:
 *    resources/python-requires.txt); the first that fits is loaded (dlopen RTLD_GLOBAL, so
 *    extension modules such as numpy resolve against it) and started without signal
 *    handlers. When none fits, fmi2Instantiate logs what each candidate lacked and returns
 *    NULL.
 *  - Thread states. A C thread that calls an FMI function for the first time gets a Python
 *    thread state that is kept (the GIL released) until the thread ends, instead of one
 *    created and destroyed by PyGILState_Ensure/Release on every call.
 *  - No crash on a failure path: every log call carries the instance name and a category
 *    (logStatusError, ...), a bad resource location or a failing import gives a NULL instance
 *    and a message, a Python exception in any call becomes fmi2Error with the exception in the
 *    log, invalid UTF-8 in fmi2SetString is refused before Python sees it.
 *  - The slave module is imported once per process; instances share its class.
 *  - Errors and warnings are always logged; OK-status messages when logging is on.
 *
 * Linux (glibc). Compiled at install time (fmus/native_build.py) and copied into each FMU.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <link.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <wchar.h>

#define EXPORT __attribute__((visibility("default")))
/* fmi3_python.c includes this file for its core and calls the FMI 2.0 functions inside: it
 * defines these first (static functions, the FMI 3.0 slave protocol's method names) */
#ifndef FMI2_API
#define FMI2_API EXPORT
#endif
#ifndef BINARY_ID
#define BINARY_ID "parafoil-cosim fmi2_python"
#endif
#ifndef PY_GET_REAL
#define PY_GET_REAL "get_real"
#define PY_SET_REAL "set_real"
#define PY_GET_INTEGER "get_integer"
#define PY_SET_INTEGER "set_integer"
#endif

/* ------------------------------------------------------------------ FMI 2.0 types ---- */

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
#define fmi2True 1
#define fmi2False 0

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;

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

/* ------------------------------------------------------- Python C API, at run time ---- */

typedef struct _object PyObject;
typedef struct _ts PyThreadState;
typedef ssize_t Py_ssize_t;
typedef int PyGILState_STATE;
#define PyGILState_UNLOCKED 1

typedef struct {
    int (*Py_IsInitialized)(void);
    void (*Py_InitializeEx)(int);
    void (*Py_SetProgramName)(const wchar_t *);
    wchar_t *(*Py_DecodeLocale)(const char *, size_t *);
    const char *(*Py_GetVersion)(void);
    int (*Py_IsFinalizing)(void);
    PyGILState_STATE (*PyGILState_Ensure)(void);
    void (*PyGILState_Release)(PyGILState_STATE);
    PyThreadState *(*PyGILState_GetThisThreadState)(void);
    PyThreadState *(*PyEval_SaveThread)(void);
    void (*PyEval_RestoreThread)(PyThreadState *);
    PyObject *(*PyImport_ImportModule)(const char *);
    PyObject *(*PyObject_GetAttrString)(PyObject *, const char *);
    PyObject *(*PyObject_Call)(PyObject *, PyObject *, PyObject *);
    PyObject *(*PyObject_VectorcallMethod)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*PyObject_Str)(PyObject *);
    int (*PyObject_IsTrue)(PyObject *);
    PyObject *(*PyUnicode_FromString)(const char *);
    PyObject *(*PyUnicode_InternFromString)(const char *);
    PyObject *(*PyUnicode_DecodeUTF8)(const char *, Py_ssize_t, const char *);
    const char *(*PyUnicode_AsUTF8AndSize)(PyObject *, Py_ssize_t *);
    PyObject *(*PyFloat_FromDouble)(double);
    double (*PyFloat_AsDouble)(PyObject *);
    PyObject *(*PyLong_FromLong)(long);
    long (*PyLong_AsLong)(PyObject *);
    PyObject *(*PyBool_FromLong)(long);
    PyObject *(*PyTuple_New)(Py_ssize_t);
    int (*PyTuple_SetItem)(PyObject *, Py_ssize_t, PyObject *);
    PyObject *(*PyList_New)(Py_ssize_t);
    int (*PyList_SetItem)(PyObject *, Py_ssize_t, PyObject *);
    int (*PyList_SetSlice)(PyObject *, Py_ssize_t, Py_ssize_t, PyObject *);
    Py_ssize_t (*PySequence_Size)(PyObject *);
    PyObject *(*PySequence_GetItem)(PyObject *, Py_ssize_t);
    PyObject *(*PyDict_New)(void);
    int (*PyDict_SetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*PyDict_GetItemString)(PyObject *, const char *);
    PyObject *(*PyBytes_FromStringAndSize)(const char *, Py_ssize_t);
    int (*PyBytes_AsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    PyObject *(*PyErr_Occurred)(void);
    void (*PyErr_Fetch)(PyObject **, PyObject **, PyObject **);
    void (*PyErr_NormalizeException)(PyObject **, PyObject **, PyObject **);
    int (*PyException_SetTraceback)(PyObject *, PyObject *);
    void (*PyErr_Clear)(void);
    void (*Py_IncRef)(PyObject *);
    void (*Py_DecRef)(PyObject *);
    PyObject *None;
    PyObject *True, *False;
} PyApi;

static PyApi py;

static const struct { const char *name; size_t offset; int required; } py_symbols[] = {
#define SYM(n, req) {#n, offsetof(PyApi, n), req}
    SYM(Py_IsInitialized, 1), SYM(Py_InitializeEx, 1), SYM(Py_SetProgramName, 0),
    SYM(Py_DecodeLocale, 1), SYM(Py_GetVersion, 1),
    SYM(PyGILState_Ensure, 1), SYM(PyGILState_Release, 1), SYM(PyGILState_GetThisThreadState, 1),
    SYM(PyEval_SaveThread, 1), SYM(PyEval_RestoreThread, 1), SYM(PyImport_ImportModule, 1),
    SYM(PyObject_GetAttrString, 1), SYM(PyObject_Call, 1), SYM(PyObject_VectorcallMethod, 1),
    SYM(PyObject_Str, 1), SYM(PyObject_IsTrue, 1), SYM(PyUnicode_FromString, 1),
    SYM(PyUnicode_InternFromString, 1), SYM(PyUnicode_DecodeUTF8, 1), SYM(PyUnicode_AsUTF8AndSize, 1),
    SYM(PyFloat_FromDouble, 1), SYM(PyFloat_AsDouble, 1), SYM(PyLong_FromLong, 1),
    SYM(PyLong_AsLong, 1), SYM(PyBool_FromLong, 1), SYM(PyTuple_New, 1), SYM(PyTuple_SetItem, 1),
    SYM(PyList_New, 1), SYM(PyList_SetItem, 1), SYM(PyList_SetSlice, 1), SYM(PySequence_Size, 1),
    SYM(PySequence_GetItem, 1), SYM(PyDict_New, 1), SYM(PyDict_SetItemString, 1),
    SYM(PyDict_GetItemString, 1), SYM(PyBytes_FromStringAndSize, 1), SYM(PyBytes_AsStringAndSize, 1),
    SYM(PyErr_Occurred, 1), SYM(PyErr_Fetch, 1), SYM(PyErr_NormalizeException, 1),
    SYM(PyException_SetTraceback, 1), SYM(PyErr_Clear, 1), SYM(Py_IncRef, 1), SYM(Py_DecRef, 1),
#undef SYM
};

#define XDECREF(o) do { if (o) py.Py_DecRef((PyObject *)(o)); } while (0)
#define PY_VECTORCALL_ARGUMENTS_OFFSET ((size_t)1 << (8 * sizeof(size_t) - 1))

#define PYTHON_VARIABLE "PARAFOIL_COSIM_FMU_PYTHON"
#define MIN_HEXVERSION 0x030A0000L   /* 3.10 */
#define MSG_MAX 8192

/* ------------------------------------------------------------------ the instance ---- */

#define COMPONENT_MAGIC 0x50464346u   /* "PFCF" */
#define STATE_MAGIC 0x50464353u       /* "PFCS" */
#define VR_CACHE 8

typedef struct {
    size_t n;
    fmi2ValueReference *vr;
    PyObject *tuple;
} VrCache;

typedef struct {
    unsigned magic;
    char *name;
    char *guid;
    char *resources;
    fmi2CallbackFunctions cb;
    int logging_on;
    unsigned categories;          /* bit mask of the categories enabled (CAT_*) */
    int visible;
    PyObject *instance;
    PyObject *queue;              /* the slave's log queue (a list) */
    VrCache cache[VR_CACHE];
    int cache_next;
    PyObject **single;            /* one-element tuples by value reference (tools that get and */
    size_t n_single;              /* set one variable per call: every connection, every signal) */
    char **strings;               /* fmi2GetString results, valid until the next call */
    size_t n_strings;
    double last_successful_time;
} Component;

typedef struct {
    unsigned magic;
    PyObject *state;
    PyObject *bytes;              /* serialized form, computed by fmi2SerializedFMUstateSize */
} State;

enum { CAT_WARNING = 1, CAT_DISCARD = 2, CAT_ERROR = 4, CAT_FATAL = 8, CAT_ALL = 16 };
static const char *const category_names[] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                             "logStatusFatal", "logAll"};

/* ------------------------------------------------------------------ logging ---------- */

static const char *category_of(fmi2Status s) {
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static unsigned category_bit(const char *category) {
    for (unsigned i = 0; i < 5; i++)
        if (strcmp(category, category_names[i]) == 0) return 1u << i;
    return 0;
}

/* The FMI logger takes a printf format: pass the message with every '%' doubled. */
static void emit(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status,
                 const char *category, const char *message) {
    if (cb == NULL || cb->logger == NULL) {
        fprintf(stderr, "[%s] %s: %s\n", name ? name : "", category, message);
        return;
    }
    size_t n = 0;
    for (const char *p = message; *p; p++) n += (*p == '%') ? 2 : 1;
    char stackbuf[1024];
    char *buf = n < sizeof stackbuf ? stackbuf : malloc(n + 1);
    if (buf == NULL) return;
    char *q = buf;
    for (const char *p = message; *p; p++) {
        *q++ = *p;
        if (*p == '%') *q++ = '%';
    }
    *q = '\0';
    cb->logger(cb->componentEnvironment, name ? name : "", status, category, buf);
    if (buf != stackbuf) free(buf);
}

static int enabled(const Component *c, fmi2Status status, const char *category) {
    if (status >= fmi2Warning && status != fmi2Pending) return 1;    /* problems are always told */
    if (!c->logging_on) return 0;
    unsigned bit = category_bit(category);
    return (c->categories & CAT_ALL) || (bit && (c->categories & bit));
}

static void logf_(const Component *c, fmi2Status status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void logf_(const Component *c, fmi2Status status, const char *fmt, ...) {
    const char *category = category_of(status);
    if (!enabled(c, status, category)) return;
    char msg[MSG_MAX];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    emit(&c->cb, c->name, status, category, msg);
}

/* ------------------------------------------------------------------ small helpers ---- */

static char *dup_str(const char *s) {
    if (s == NULL) return NULL;
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_dir(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* Whole file into a malloc'd string (NULL if unreadable or larger than max). */
static char *read_file(const char *path, size_t max) {
    FILE *f = fopen(path, "rb");
    if (f == NULL) return NULL;
    char *buf = malloc(max + 1);
    size_t n = buf ? fread(buf, 1, max + 1, f) : 0;
    fclose(f);
    if (buf == NULL || n > max) {
        free(buf);
        return NULL;
    }
    buf[n] = '\0';
    return buf;
}

/* The first line of a file that is not empty or a comment, stripped (into out). */
static int first_line(const char *path, char *out, size_t size) {
    char *text = read_file(path, 65536);
    if (text == NULL) return 0;
    int found = 0;
    for (char *line = strtok(text, "\r\n"); line; line = strtok(NULL, "\r\n")) {
        while (*line == ' ' || *line == '\t') line++;
        size_t n = strlen(line);
        while (n && (line[n - 1] == ' ' || line[n - 1] == '\t')) line[--n] = '\0';
        if (n == 0 || line[0] == '#') continue;
        snprintf(out, size, "%s", line);
        found = 1;
        break;
    }
    free(text);
    return found;
}

/* The path of this shared library, and the model identifier its file name carries. */
static void own_path(char *path, size_t size, char *model, size_t msize) {
    Dl_info info;
    path[0] = model[0] = '\0';
    if (dladdr((void *)&own_path, &info) && info.dli_fname) {
        snprintf(path, size, "%s", info.dli_fname);
        const char *base = strrchr(info.dli_fname, '/');
        snprintf(model, msize, "%s", base ? base + 1 : info.dli_fname);
        char *dot = strrchr(model, '.');
        if (dot) *dot = '\0';
    }
}

/* fmuResourceLocation (a file: URI; a plain absolute path is accepted too) to a folder path. */
static int resource_folder(const char *uri, char *out, size_t size, char *why, size_t wsize) {
    if (uri == NULL || *uri == '\0') {
        snprintf(why, wsize, "fmuResourceLocation is %s; expected a file:// URI of the FMU's "
                 "resources folder", uri ? "empty" : "NULL");
        return 0;
    }
    const char *p = uri;
    if (strncasecmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//", 2) == 0) {
            p += 2;
            if (strncasecmp(p, "localhost/", 10) == 0) p += 9;
            else if (*p != '/') {
                snprintf(why, wsize, "fmuResourceLocation '%s' names a remote host; expected "
                         "file:///path/to/resources", uri);
                return 0;
            }
        }
    } else if (*p != '/') {
        snprintf(why, wsize, "fmuResourceLocation '%s' is not a file: URI; expected "
                 "file:///path/to/resources", uri);
        return 0;
    }
    size_t n = 0;
    for (; *p && n + 1 < size; p++) {
        if (*p == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long v = strtol(hex, &end, 16);
            if (*end == '\0' && v > 0) {
                out[n++] = (char)v;
                p += 2;
                continue;
            }
        }
        out[n++] = *p;
    }
    out[n] = '\0';
    while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
    char probe[PATH_MAX + 32];
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", out);
    if (is_file(probe)) return 1;
    snprintf(probe, sizeof probe, "%s/resources/slavemodule.txt", out);   /* the FMU's root given */
    if (is_file(probe)) {
        strncat(out, "/resources", size - strlen(out) - 1);
        return 1;
    }
    if (!is_dir(out))
        snprintf(why, wsize, "the resources folder '%s' (fmuResourceLocation '%s') does not exist",
                 out, uri);
    else
        snprintf(why, wsize, "the folder '%s' (fmuResourceLocation '%s') has no slavemodule.txt: "
                 "it is not the resources folder of this FMU", out, uri);
    return 0;
}

/* ------------------------------------------------------- finding the interpreter ---- */

static pthread_mutex_t init_lock = PTHREAD_MUTEX_INITIALIZER;
static int py_ready = 0;               /* the API table is filled and an interpreter runs */
static char py_origin[PATH_MAX + 128]; /* how it was found, for the log */
static pthread_key_t unpin_key;
static PyObject *bridge = NULL;        /* the bridge namespace (dict) */
static PyObject *slave_class = NULL;
static char slave_module[256];

static int resolve(void *handle, char *why, size_t wsize) {
    for (size_t i = 0; i < sizeof py_symbols / sizeof py_symbols[0]; i++) {
        void *f = dlsym(handle, py_symbols[i].name);
        if (f == NULL && py_symbols[i].required) {
            snprintf(why, wsize, "the Python library lacks the function %s (is it CPython >= 3.10?)",
                     py_symbols[i].name);
            return 0;
        }
        memcpy((char *)&py + py_symbols[i].offset, &f, sizeof f);
    }
    void *fin = dlsym(handle, "Py_IsFinalizing");
    if (fin == NULL) fin = dlsym(handle, "_Py_IsFinalizing");
    memcpy(&py.Py_IsFinalizing, &fin, sizeof fin);
    py.None = dlsym(handle, "_Py_NoneStruct");
    py.True = dlsym(handle, "_Py_TrueStruct");
    py.False = dlsym(handle, "_Py_FalseStruct");
    if (py.None == NULL || py.True == NULL || py.False == NULL) {
        snprintf(why, wsize, "the Python library lacks _Py_NoneStruct, _Py_TrueStruct or _Py_FalseStruct");
        return 0;
    }
    return 1;
}

static int version_ok(char *why, size_t wsize) {
    const char *v = py.Py_GetVersion();
    int major = 0, minor = 0;
    if (sscanf(v, "%d.%d", &major, &minor) != 2 || major != 3 || minor < 10) {
        snprintf(why, wsize, "Python %.20s; the FMU needs CPython >= 3.10", v);
        return 0;
    }
    return 1;
}

static int find_libpython_cb(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    const char *name = info->dlpi_name;
    const char *base = name ? strrchr(name, '/') : NULL;
    base = base ? base + 1 : name;
    if (base && strncmp(base, "libpython3", 10) == 0 && strstr(base, ".so")) {
        snprintf((char *)data, PATH_MAX, "%s", name);
        return 1;
    }
    return 0;
}

/* A Python already in the process: its symbols in the global scope (a python executable,
 * shared or static, or a host that loaded libpython globally), or a libpython loaded locally.
 * Returns 1 and the handle to resolve the API from (RTLD_DEFAULT is NULL: hence the flag). */
static int python_in_process(void **handle) {
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") && dlsym(RTLD_DEFAULT, "PyGILState_Ensure")) {
        *handle = RTLD_DEFAULT;
        return 1;
    }
    char path[PATH_MAX] = "";
    dl_iterate_phdr(find_libpython_cb, path);
    if (path[0]) {
        void *h = dlopen(path, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);   /* promote to global */
        if (h && dlsym(h, "Py_IsInitialized")) {
            *handle = h;
            return 1;
        }
    }
    return 0;
}

typedef struct {
    char executable[PATH_MAX];
    char library[PATH_MAX];
    char version[32];
    long hexversion;
    char *paths;                  /* newline-separated sys.path */
    char missing[512];
    char problem[PATH_MAX + 1024];
} Interp;

/* Run `exe resources/python-probe.py modules...` and read its description. */
static int probe(const char *exe, const char *resources, char *const *modules, Interp *it) {
    memset(it, 0, sizeof *it);
    char script[PATH_MAX + 32];
    snprintf(script, sizeof script, "%s/python-probe.py", resources);
    if (!is_file(script)) {
        snprintf(it->problem, sizeof it->problem, "the FMU has no %s", script);
        return 0;
    }
    char *argv[40];
    int argc = 0;
    argv[argc++] = (char *)exe;
    argv[argc++] = script;
    for (int i = 0; modules && modules[i] && argc < 38; i++) argv[argc++] = modules[i];
    argv[argc] = NULL;

    int fd[2];
    if (pipe2(fd, O_CLOEXEC) != 0) {
        snprintf(it->problem, sizeof it->problem, "pipe: %s", strerror(errno));
        return 0;
    }
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fd[1], 1);
    posix_spawn_file_actions_adddup2(&fa, fd[1], 2);
    posix_spawnattr_t attr;
    posix_spawnattr_init(&attr);
    sigset_t none;
    sigemptyset(&none);
    posix_spawnattr_setsigmask(&attr, &none);
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK);
    extern char **environ;
    pid_t pid;
    int rc = strchr(exe, '/') ? posix_spawn(&pid, exe, &fa, &attr, argv, environ)
                              : posix_spawnp(&pid, exe, &fa, &attr, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    posix_spawnattr_destroy(&attr);
    close(fd[1]);
    if (rc != 0) {
        close(fd[0]);
        snprintf(it->problem, sizeof it->problem, "cannot run it (%s)", strerror(rc));
        return 0;
    }
    size_t cap = 65536, len = 0;
    char *out = malloc(cap);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    int timed_out = 0;
    while (out) {
        struct pollfd p = {fd[0], POLLIN, 0};
        int r = poll(&p, 1, 1000);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        if (t1.tv_sec - t0.tv_sec > 30) { timed_out = 1; break; }
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) continue;
        if (len + 4096 > cap) {
            if (cap >= (1u << 22)) break;
            char *bigger = realloc(out, cap *= 2);
            if (!bigger) break;
            out = bigger;
        }
        ssize_t n = read(fd[0], out + len, cap - len - 1);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        len += (size_t)n;
    }
    close(fd[0]);
    if (timed_out) kill(pid, SIGKILL);
    int status = 0;
    pid_t w;
    do { w = waitpid(pid, &status, 0); } while (w < 0 && errno == EINTR);
    if (out == NULL) {
        snprintf(it->problem, sizeof it->problem, "out of memory");
        return 0;
    }
    out[len] = '\0';
    if (timed_out) {
        snprintf(it->problem, sizeof it->problem, "the probe did not finish within 30 s");
        free(out);
        return 0;
    }
    if (strncmp(out, "pfc-python-probe ", 17) != 0 || strstr(out, "\nend") == NULL) {
        char *nl = strrchr(out, '\n');
        while (nl && nl > out && nl[1] == '\0') { *nl = '\0'; nl = strrchr(out, '\n'); }
        const char *last = nl ? nl + 1 : out;
        if (w == pid && WIFEXITED(status) && WEXITSTATUS(status) == 127)
            snprintf(it->problem, sizeof it->problem, "not found");
        else
            snprintf(it->problem, sizeof it->problem, "it did not run the probe (%.300s)",
                     *last ? last : "no output");
        free(out);
        return 0;
    }
    size_t paths_len = 0;
    it->paths = calloc(1, len + 1);
    for (char *line = strtok(out, "\n"); line; line = strtok(NULL, "\n")) {
        char *sp = strchr(line, ' ');
        const char *value = sp ? sp + 1 : "";
        if (sp) *sp = '\0';
        if (strcmp(line, "executable") == 0) snprintf(it->executable, sizeof it->executable, "%s", value);
        else if (strcmp(line, "version") == 0) snprintf(it->version, sizeof it->version, "%s", value);
        else if (strcmp(line, "hexversion") == 0) it->hexversion = strtol(value, NULL, 10);
        else if (strcmp(line, "library") == 0) snprintf(it->library, sizeof it->library, "%s", value);
        else if (strcmp(line, "library-missing") == 0)
            snprintf(it->problem, sizeof it->problem, "%s", value);
        else if (strcmp(line, "implementation") == 0 && strcmp(value, "cpython") != 0)
            snprintf(it->problem, sizeof it->problem, "%s is not CPython", value);
        else if (strcmp(line, "path") == 0 && it->paths) {
            size_t n = strlen(value);
            memcpy(it->paths + paths_len, value, n);
            paths_len += n;
            it->paths[paths_len++] = '\n';
        } else if (strcmp(line, "missing") == 0) {
            size_t used = strlen(it->missing);
            snprintf(it->missing + used, sizeof it->missing - used, "%s%s", used ? ", " : "", value);
        }
    }
    free(out);
    if (it->problem[0] == '\0' && it->hexversion < MIN_HEXVERSION)
        snprintf(it->problem, sizeof it->problem, "Python %s is too old (the FMU needs >= 3.10)",
                 it->version);
    if (it->problem[0] == '\0' && it->missing[0])
        snprintf(it->problem, sizeof it->problem, "Python %s has no module %s", it->version, it->missing);
    if (it->problem[0] == '\0' && !is_file(it->library))
        snprintf(it->problem, sizeof it->problem, "its library %s is missing", it->library);
    return it->problem[0] == '\0';
}

static void unpin_thread(void *arg);

/* Load and start the interpreter `it`. Returns 1 on success. */
static int start_interpreter(const Interp *it, char *why, size_t wsize) {
    void *h = dlopen(it->library, RTLD_NOW | RTLD_GLOBAL);
    if (h == NULL) {
        snprintf(why, wsize, "cannot load %s: %s", it->library, dlerror());
        return 0;
    }
    if (!resolve(h, why, wsize) || !version_ok(why, wsize)) return 0;
    if (py.Py_IsInitialized()) return 1;     /* started meanwhile by another copy of this binary */
    if (py.Py_SetProgramName == NULL) {
        snprintf(why, wsize, "Python %s has no Py_SetProgramName (Python >= 3.15 is not supported "
                 "by this binary when it starts the interpreter itself)", it->version);
        return 0;
    }
    static wchar_t *program;            /* must outlive the interpreter */
    program = py.Py_DecodeLocale(it->executable, NULL);
    if (program) py.Py_SetProgramName(program);
    py.Py_InitializeEx(0);              /* 0: the host's signal handlers stay */
    if (!py.Py_IsInitialized()) {
        snprintf(why, wsize, "Python %s at %s did not start", it->version, it->executable);
        return 0;
    }
    return 2;
}

/* Let the candidates speak in order; on success py is filled and the interpreter runs. */
static int choose_interpreter(const char *resources, char *report, size_t rsize, Interp *chosen,
                              const char **origin) {
    char requires_path[PATH_MAX + 32], line[PATH_MAX];
    char *modules[32];
    int nmod = 0;
    static char modbuf[2048];
    snprintf(requires_path, sizeof requires_path, "%s/python-requires.txt", resources);
    char *req = read_file(requires_path, sizeof modbuf - 1);
    if (req) {
        snprintf(modbuf, sizeof modbuf, "%s", req);
        free(req);
        for (char *m = strtok(modbuf, " \t\r\n"); m && nmod < 31; m = strtok(NULL, " \t\r\n"))
            if (m[0] != '#') modules[nmod++] = m;
    }
    modules[nmod] = NULL;

    struct { const char *label; char exe[PATH_MAX]; const char *absent; } cand[4];
    memset(cand, 0, sizeof cand);
    int n = 0;
    const char *env = getenv(PYTHON_VARIABLE);
    report[0] = '\0';
    size_t used = 0;
#define SAY(...) do { used += (size_t)snprintf(report + used, used < rsize ? rsize - used : 0, __VA_ARGS__); \
                      if (used >= rsize) used = rsize - 1; } while (0)
    cand[n].label = PYTHON_VARIABLE;
    if (env && *env) {
        snprintf(cand[n].exe, sizeof cand[n].exe, "%s", env);
        if (is_dir(cand[n].exe)) strncat(cand[n].exe, "/bin/python3", sizeof cand[n].exe - strlen(cand[n].exe) - 1);
    } else cand[n].absent = "not set";
    n++;
    cand[n].label = "resources/python.txt";
    snprintf(requires_path, sizeof requires_path, "%s/python.txt", resources);
    if (first_line(requires_path, line, sizeof line)) snprintf(cand[n].exe, sizeof cand[n].exe, "%s", line);
    else cand[n].absent = "names no interpreter";
    n++;
    cand[n].label = "the Python the FMU was built with";
    cand[n].absent = "not recorded (no resources/python-built-with.txt)";
    snprintf(requires_path, sizeof requires_path, "%s/python-built-with.txt", resources);
    char *record = read_file(requires_path, 1 << 20);
    if (record) {
        char *p = strstr(record, "\nexecutable ");
        if (p) {
            p += 12;
            char *e = strchr(p, '\n');
            if (e) *e = '\0';
            snprintf(cand[n].exe, sizeof cand[n].exe, "%s", p);
            cand[n].absent = NULL;
        }
        free(record);
    }
    n++;
    cand[n].label = "python3 on PATH";
    snprintf(cand[n].exe, sizeof cand[n].exe, "python3");
    n++;

    for (int i = 0; i < n; i++) {
        if (cand[i].absent) {
            SAY("\n  %s: %s", cand[i].label, cand[i].absent);
            continue;
        }
        if (strchr(cand[i].exe, '/') && !is_file(cand[i].exe)) {
            SAY("\n  %s: %s does not exist", cand[i].label, cand[i].exe);
            continue;
        }
        Interp it;
        if (!probe(cand[i].exe, resources, modules, &it)) {
            SAY("\n  %s (%s): %s", cand[i].label, cand[i].exe, it.problem);
            free(it.paths);
            continue;
        }
        char why[1024] = "";
        int started = start_interpreter(&it, why, sizeof why);
        if (!started) {
            SAY("\n  %s (%s): %s", cand[i].label, it.executable, why);
            free(it.paths);
            continue;
        }
        *chosen = it;
        *origin = cand[i].label;
        return started;
    }
#undef SAY
    return 0;
}

/* Cross-copy lock: each FMU carries its own copy of this binary, with its own statics; the
 * interpreter must be started once per process. flock on separately opened descriptors
 * excludes within a process too. */
static int process_lock(void) {
    char path[PATH_MAX];
    const char *tmp = getenv("TMPDIR");
    snprintf(path, sizeof path, "%s/.pfc-fmi2-python-%u.lock", tmp && *tmp ? tmp : "/tmp", (unsigned)getuid());
    int fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0600);
    if (fd >= 0) while (flock(fd, LOCK_EX) != 0 && errno == EINTR) {}
    return fd;
}

static void process_unlock(int fd) {
    if (fd >= 0) {
        flock(fd, LOCK_UN);
        close(fd);
    }
}

static void format_exception(char *out, size_t size);

/* What the probe of the interpreter this binary started saw, for the bridge's configure(). */
static char pending_executable[PATH_MAX];
static char *pending_sys_paths;

/* Make sure an interpreter runs; `c` receives the log. Returns 1 on success. */
static int ensure_python(Component *c) {
    pthread_mutex_lock(&init_lock);
    if (py_ready) {
        pthread_mutex_unlock(&init_lock);
        return 1;
    }
    char why[MSG_MAX] = "";
    int ok = 0, fd = -1;
    void *h = NULL;
    int found = python_in_process(&h);
    if (!found) {
        fd = process_lock();
        found = python_in_process(&h);  /* another FMU may have started it meanwhile */
    }
    if (found) {
        if (!resolve(h, why, sizeof why) || !version_ok(why, sizeof why)) {
            logf_(c, fmi2Error, "fmi2Instantiate: the Python in this process cannot run the FMU: %s", why);
        } else if (!py.Py_IsInitialized()) {
            /* linked into the process but not started: start it with its own defaults */
            py.Py_InitializeEx(0);
            py.PyEval_SaveThread();
            const char *v = py.Py_GetVersion();
            snprintf(py_origin, sizeof py_origin, "the Python %.*s linked into this process, started by the FMU",
                     (int)strcspn(v, " "), v);
            ok = 1;
        } else {
            const char *v = py.Py_GetVersion();
            snprintf(py_origin, sizeof py_origin, "the Python %.*s running in this process",
                     (int)strcspn(v, " "), v);
            ok = 1;
        }
    } else {
        char report[6000];
        Interp it;
        const char *origin = "";
        int started = choose_interpreter(c->resources, report, sizeof report, &it, &origin);
        if (!started) {
            char requires_path[PATH_MAX + 32], mods[256] = "";
            snprintf(requires_path, sizeof requires_path, "%s/python-requires.txt", c->resources);
            char *req = read_file(requires_path, 4096);
            if (req) {
                size_t u = 0;
                for (char *m = strtok(req, " \t\r\n"); m; m = strtok(NULL, " \t\r\n"))
                    if (m[0] != '#') u += (size_t)snprintf(mods + u, u < sizeof mods ? sizeof mods - u : 0, "%s%s",
                                                           u ? ", " : "", m);
                free(req);
            }
            logf_(c, fmi2Error,
                  "fmi2Instantiate: no usable Python for this FMU. It runs its model in CPython >= 3.10 "
                  "with a shared libpython%s%s, started inside this process when the host has none. "
                  "Tried, in order:%s\nFix: install what is missing into one of these, or name a Python "
                  "that has it with %s=/path/to/python3 (or in the FMU's resources/python.txt).",
                  mods[0] ? " and the modules " : "", mods, report, PYTHON_VARIABLE);
        } else {
            if (started == 2) {
                /* load_bridge() completes sys.path with what the probe saw (configure) */
                snprintf(pending_executable, sizeof pending_executable, "%s", it.executable);
                pending_sys_paths = it.paths;
                it.paths = NULL;
                py.PyEval_SaveThread();     /* release the GIL, keeping this thread's state */
            }
            snprintf(py_origin, sizeof py_origin, "Python %s at %s (%s), started by the FMU", it.version,
                     it.executable, origin);
            free(it.paths);
            ok = 1;
        }
    }
    process_unlock(fd);
    if (ok) {
        pthread_key_create(&unpin_key, unpin_thread);
        py_ready = 1;
    }
    pthread_mutex_unlock(&init_lock);
    return ok;
}

/* ------------------------------------------------------------------ thread states ---- */

static __thread int thread_pinned;

/* The first call from a thread Python does not know: create its thread state once and keep
 * it (GIL released); PyGILState_Ensure/Release then only take and give the GIL. */
static void pin_thread(void) {
    thread_pinned = 1;
    if (py.PyGILState_GetThisThreadState() != NULL) return;
    py.PyGILState_Ensure();
    py.PyEval_SaveThread();
    pthread_setspecific(unpin_key, (void *)1);
}

static void unpin_thread(void *arg) {
    (void)arg;
    if (!py.Py_IsInitialized || !py.Py_IsInitialized()) return;
    if (py.Py_IsFinalizing == NULL || py.Py_IsFinalizing()) return;   /* leave it to finalization */
    PyThreadState *ts = py.PyGILState_GetThisThreadState();
    if (ts == NULL) return;
    py.PyEval_RestoreThread(ts);
    py.PyGILState_Release(PyGILState_UNLOCKED);    /* count 1 -> 0: deleted, GIL released */
}

static inline PyGILState_STATE enter(void) {
    if (!thread_pinned) pin_thread();
    return py.PyGILState_Ensure();
}

static inline void leave(PyGILState_STATE g) { py.PyGILState_Release(g); }

/* ------------------------------------------------------------------ Python helpers ---- */

static PyObject *s_get_real, *s_get_integer, *s_get_boolean, *s_get_string, *s_set_real,
    *s_set_integer, *s_set_boolean, *s_set_string, *s_do_step, *s_setup_experiment,
    *s_enter_initialization_mode, *s_exit_initialization_mode, *s_terminate, *s_get_fmu_state,
    *s_set_fmu_state, *s_to_bytes, *s_from_bytes, *s_get_log_queue;

static int intern_names(void) {
    struct { PyObject **slot; const char *name; } names[] = {
        {&s_get_real, PY_GET_REAL}, {&s_get_integer, PY_GET_INTEGER}, {&s_get_boolean, "get_boolean"},
        {&s_get_string, "get_string"}, {&s_set_real, PY_SET_REAL}, {&s_set_integer, PY_SET_INTEGER},
        {&s_set_boolean, "set_boolean"}, {&s_set_string, "set_string"}, {&s_do_step, "do_step"},
        {&s_setup_experiment, "setup_experiment"},
        {&s_enter_initialization_mode, "enter_initialization_mode"},
        {&s_exit_initialization_mode, "exit_initialization_mode"}, {&s_terminate, "terminate"},
        {&s_get_fmu_state, "_get_fmu_state"}, {&s_set_fmu_state, "_set_fmu_state"},
        {&s_to_bytes, "_fmu_state_to_bytes"}, {&s_from_bytes, "_fmu_state_from_bytes"},
        {&s_get_log_queue, "_get_log_queue"},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        if (*names[i].slot) continue;
        *names[i].slot = py.PyUnicode_InternFromString(names[i].name);
        if (*names[i].slot == NULL) return 0;
    }
    return 1;
}

/* The pending exception as text (the bridge's describe() when it is loaded); clears it. */
static void format_exception(char *out, size_t size) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.PyErr_Fetch(&type, &value, &tb);
    if (type == NULL) {
        snprintf(out, size, "unknown error (no Python exception set)");
        return;
    }
    py.PyErr_NormalizeException(&type, &value, &tb);
    if (value && tb) py.PyException_SetTraceback(value, tb);
    PyObject *text = NULL;
    PyObject *describe = bridge ? py.PyDict_GetItemString(bridge, "describe") : NULL;
    if (describe && value) {
        PyObject *tuple = py.PyTuple_New(1);
        if (tuple) {
            py.Py_IncRef(value);
            py.PyTuple_SetItem(tuple, 0, value);
            text = py.PyObject_Call(describe, tuple, NULL);
            XDECREF(tuple);
        }
        if (text == NULL) py.PyErr_Clear();
    }
    if (text == NULL && value) text = py.PyObject_Str(value);
    if (text == NULL) py.PyErr_Clear();
    const char *s = text ? py.PyUnicode_AsUTF8AndSize(text, NULL) : NULL;
    if (s == NULL) py.PyErr_Clear();
    snprintf(out, size, "%s", s ? s : "an exception that cannot be shown");
    XDECREF(text);
    XDECREF(type);
    XDECREF(value);
    XDECREF(tb);
}

/* Forward the slave's queued log messages to the host, then empty the queue. */
static void drain_log(Component *c) {
    PyObject *q = c->queue;
    if (q == NULL) return;
    Py_ssize_t n = py.PySequence_Size(q);
    if (n <= 0) {
        if (n < 0) py.PyErr_Clear();
        return;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *m = py.PySequence_GetItem(q, i);
        if (m == NULL) { py.PyErr_Clear(); continue; }
        PyObject *st = py.PyObject_GetAttrString(m, "status");
        PyObject *cat = py.PyObject_GetAttrString(m, "category");
        PyObject *msg = py.PyObject_GetAttrString(m, "msg");
        py.PyErr_Clear();
        long s = st ? py.PyLong_AsLong(st) : 0;
        if (s == -1 && py.PyErr_Occurred()) { py.PyErr_Clear(); s = 0; }
        if (s < 0 || s > fmi2Pending) s = fmi2Error;
        const char *category = NULL;
        if (cat && cat != py.None) {
            category = py.PyUnicode_AsUTF8AndSize(cat, NULL);
            if (category == NULL) py.PyErr_Clear();
        }
        if (category == NULL || *category == '\0') category = category_of((fmi2Status)s);
        PyObject *text = msg ? py.PyObject_Str(msg) : NULL;
        const char *t = text ? py.PyUnicode_AsUTF8AndSize(text, NULL) : NULL;
        if (t == NULL) { py.PyErr_Clear(); t = "(a log message that cannot be shown)"; }
        if (enabled(c, (fmi2Status)s, category)) emit(&c->cb, c->name, (fmi2Status)s, category, t);
        XDECREF(text);
        XDECREF(st);
        XDECREF(cat);
        XDECREF(msg);
        XDECREF(m);
    }
    if (py.PyList_SetSlice(q, 0, n, NULL) != 0) py.PyErr_Clear();
}

/* Report the pending Python exception of `what` and return fmi2Error. */
static fmi2Status py_error(Component *c, const char *what) {
    char text[MSG_MAX];
    format_exception(text, sizeof text);
    drain_log(c);
    logf_(c, fmi2Error, "%s failed: %s", what, text);
    return fmi2Error;
}

/* The status a slave method's result carries: None (pythonfmu's protocol) is OK; an int
 * 0..4 is an fmi2Status the slave reports itself (this binary's extension). */
static fmi2Status result_status(PyObject *r) {
    if (r == NULL || r == py.None) return fmi2OK;
    long s = py.PyLong_AsLong(r);
    if (s == -1 && py.PyErr_Occurred()) {
        py.PyErr_Clear();
        return fmi2OK;
    }
    return (s >= fmi2OK && s <= fmi2Fatal) ? (fmi2Status)s : fmi2OK;
}

static PyObject *call0(PyObject *obj, PyObject *name) {
    PyObject *args[1] = {obj};
    return py.PyObject_VectorcallMethod(name, args, 1 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

static PyObject *call1(PyObject *obj, PyObject *name, PyObject *a) {
    PyObject *args[2] = {obj, a};
    return py.PyObject_VectorcallMethod(name, args, 2 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

static PyObject *call2(PyObject *obj, PyObject *name, PyObject *a, PyObject *b) {
    PyObject *args[3] = {obj, a, b};
    return py.PyObject_VectorcallMethod(name, args, 3 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

static PyObject *call3(PyObject *obj, PyObject *name, PyObject *a, PyObject *b, PyObject *d) {
    PyObject *args[4] = {obj, a, b, d};
    return py.PyObject_VectorcallMethod(name, args, 4 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

#define SINGLE_MAX 65536

/* A tuple of the value references (masters pass the same arrays step after step: cached). */
static PyObject *vr_tuple(Component *c, const fmi2ValueReference vr[], size_t n) {
    if (n == 1 && vr[0] < SINGLE_MAX) {
        if (vr[0] >= c->n_single) {
            size_t size = c->n_single ? c->n_single : 64;
            while (size <= vr[0]) size *= 2;
            PyObject **grown = realloc(c->single, size * sizeof *grown);
            if (grown == NULL) return NULL;
            memset(grown + c->n_single, 0, (size - c->n_single) * sizeof *grown);
            c->single = grown;
            c->n_single = size;
        }
        PyObject *t = c->single[vr[0]];
        if (t == NULL) {
            PyObject *v = py.PyLong_FromLong((long)vr[0]);
            t = py.PyTuple_New(1);
            if (v == NULL || t == NULL || py.PyTuple_SetItem(t, 0, v) != 0) {
                XDECREF(t);
                return NULL;
            }
            c->single[vr[0]] = t;
        }
        py.Py_IncRef(t);
        return t;
    }
    for (int i = 0; i < VR_CACHE; i++) {
        VrCache *e = &c->cache[i];
        if (e->tuple && e->n == n && memcmp(e->vr, vr, n * sizeof *vr) == 0) {
            py.Py_IncRef(e->tuple);
            return e->tuple;
        }
    }
    PyObject *t = py.PyTuple_New((Py_ssize_t)n);
    if (t == NULL) return NULL;
    for (size_t i = 0; i < n; i++) {
        PyObject *v = py.PyLong_FromLong((long)vr[i]);
        if (v == NULL || py.PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            XDECREF(t);
            return NULL;
        }
    }
    if (n <= 256) {
        VrCache *e = &c->cache[c->cache_next];
        c->cache_next = (c->cache_next + 1) % VR_CACHE;
        XDECREF(e->tuple);
        free(e->vr);
        e->vr = malloc(n ? n * sizeof *vr : 1);
        if (e->vr) {
            memcpy(e->vr, vr, n * sizeof *vr);
            e->n = n;
            e->tuple = t;
            py.Py_IncRef(t);
        } else {
            e->tuple = NULL;
        }
    }
    return t;
}

/* ------------------------------------------------------------------ the bridge -------- */

static int load_bridge(Component *c) {
    if (bridge) return 1;
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/pfc-fmi2-bridge.py", c->resources);
    char *source = read_file(path, 1 << 20);
    if (source == NULL) {
        logf_(c, fmi2Error, "fmi2Instantiate: the FMU's %s is missing or unreadable", path);
        return 0;
    }
    PyObject *builtins = py.PyImport_ImportModule("builtins");
    PyObject *compile = builtins ? py.PyObject_GetAttrString(builtins, "compile") : NULL;
    PyObject *exec = builtins ? py.PyObject_GetAttrString(builtins, "exec") : NULL;
    PyObject *ns = py.PyDict_New();
    PyObject *code = NULL, *r = NULL;
    int ok = 0;
    if (compile && exec && ns) {
        PyObject *file = py.PyUnicode_FromString(path);
        py.PyDict_SetItemString(ns, "__builtins__", builtins);
        py.PyDict_SetItemString(ns, "__name__", py.PyUnicode_FromString("pfc_fmi2_bridge"));
        if (file) py.PyDict_SetItemString(ns, "__file__", file);
        PyObject *src = py.PyUnicode_FromString(source);
        PyObject *mode = py.PyUnicode_FromString("exec");
        PyObject *cargs = py.PyTuple_New(3);
        if (src && file && mode && cargs) {
            py.PyTuple_SetItem(cargs, 0, src);
            py.PyTuple_SetItem(cargs, 1, file);
            py.PyTuple_SetItem(cargs, 2, mode);
            src = file = mode = NULL;
            code = py.PyObject_Call(compile, cargs, NULL);
        }
        XDECREF(src);
        XDECREF(file);
        XDECREF(mode);
        XDECREF(cargs);
        if (code) {
            PyObject *eargs = py.PyTuple_New(2);
            if (eargs) {
                py.Py_IncRef(code);
                py.Py_IncRef(ns);
                py.PyTuple_SetItem(eargs, 0, code);
                py.PyTuple_SetItem(eargs, 1, ns);
                r = py.PyObject_Call(exec, eargs, NULL);
                XDECREF(eargs);
            }
        }
        ok = r != NULL;
    }
    free(source);
    if (!ok) {
        char text[MSG_MAX];
        format_exception(text, sizeof text);
        logf_(c, fmi2Error, "fmi2Instantiate: the FMU's %s does not run: %s", path, text);
        XDECREF(ns);
    } else {
        bridge = ns;
    }
    XDECREF(r);
    XDECREF(code);
    XDECREF(compile);
    XDECREF(exec);
    XDECREF(builtins);
    if (ok && pending_sys_paths) {
        /* this binary started the interpreter: complete sys.path as the probe saw it */
        Py_ssize_t n = 0;
        for (const char *p = pending_sys_paths; *p; p++) n += (*p == '\n');
        PyObject *configure = py.PyDict_GetItemString(bridge, "configure");
        PyObject *plist = py.PyList_New(n);
        PyObject *exe = py.PyUnicode_FromString(pending_executable);
        PyObject *t = py.PyTuple_New(2);
        if (configure && plist && exe && t) {
            Py_ssize_t k = 0;
            for (char *line = strtok(pending_sys_paths, "\n"); line && k < n; line = strtok(NULL, "\n")) {
                PyObject *s = py.PyUnicode_DecodeUTF8(line, (Py_ssize_t)strlen(line), "surrogateescape");
                if (s == NULL) {
                    py.PyErr_Clear();
                    s = py.PyUnicode_FromString("");
                }
                py.PyList_SetItem(plist, k++, s);
            }
            for (; k < n; k++) py.PyList_SetItem(plist, k, py.PyUnicode_FromString(""));
            py.PyTuple_SetItem(t, 0, exe);
            py.PyTuple_SetItem(t, 1, plist);
            exe = plist = NULL;
            PyObject *rr = py.PyObject_Call(configure, t, NULL);
            if (rr == NULL) py_error(c, "fmi2Instantiate: completing sys.path");
            XDECREF(rr);
        }
        XDECREF(t);
        XDECREF(plist);
        XDECREF(exe);
        free(pending_sys_paths);
        pending_sys_paths = NULL;
    }
    return ok;
}

/* The slave class (imported once per process; later instances share it). */
static PyObject *get_slave_class(Component *c) {
    char path[PATH_MAX + 32], module[256];
    snprintf(path, sizeof path, "%s/slavemodule.txt", c->resources);
    if (!first_line(path, module, sizeof module)) {
        logf_(c, fmi2Error, "fmi2Instantiate: %s is empty or unreadable", path);
        return NULL;
    }
    for (const char *p = module; *p; p++)
        if (!((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') ||
              *p == '_' || *p == '.')) {
            logf_(c, fmi2Error, "fmi2Instantiate: %s names '%s', not a Python module name", path, module);
            return NULL;
        }
    if (slave_class && strcmp(module, slave_module) == 0) {
        py.Py_IncRef(slave_class);
        return slave_class;
    }
    char self[PATH_MAX], model[256];
    own_path(self, sizeof self, model, sizeof model);
    PyObject *load = py.PyDict_GetItemString(bridge, "load_class");
    PyObject *args = py.PyTuple_New(3);
    PyObject *a0 = py.PyUnicode_FromString(c->resources), *a1 = py.PyUnicode_FromString(module),
             *a2 = py.PyUnicode_FromString(model);
    PyObject *cls = NULL;
    if (load && args && a0 && a1 && a2) {
        py.PyTuple_SetItem(args, 0, a0);
        py.PyTuple_SetItem(args, 1, a1);
        py.PyTuple_SetItem(args, 2, a2);
        a0 = a1 = a2 = NULL;
        cls = py.PyObject_Call(load, args, NULL);
    }
    XDECREF(args);
    XDECREF(a0);
    XDECREF(a1);
    XDECREF(a2);
    if (cls == NULL) {
        char text[MSG_MAX];
        format_exception(text, sizeof text);
        logf_(c, fmi2Error, "fmi2Instantiate: the FMU's Python code (%s, in %s) cannot be loaded into %s: %s",
              module, c->resources, py_origin, text);
        return NULL;
    }
    XDECREF(slave_class);
    slave_class = cls;
    py.Py_IncRef(cls);
    snprintf(slave_module, sizeof slave_module, "%s", module);
    return cls;
}

/* A new Python instance of the slave for `c` (c->instance, c->queue); 1 on success. */
static int new_instance(Component *c) {
    PyObject *cls = get_slave_class(c);
    if (cls == NULL) return 0;
    PyObject *kwargs = py.PyDict_New();
    PyObject *args = py.PyTuple_New(0);
    int ok = 0;
    if (kwargs && args) {
        struct { const char *key; PyObject *value; } kw[] = {
            {"instance_name", py.PyUnicode_FromString(c->name)},
            {"resources", py.PyUnicode_FromString(c->resources)},
            {"visible", py.PyBool_FromLong(c->visible)},
            {"fmu_guid", py.PyUnicode_FromString(c->guid ? c->guid : "")},
            {"fmi_binary", py.PyUnicode_FromString(BINARY_ID)},
        };
        ok = 1;
        for (size_t i = 0; i < sizeof kw / sizeof kw[0]; i++) {
            if (kw[i].value == NULL || py.PyDict_SetItemString(kwargs, kw[i].key, kw[i].value) != 0) ok = 0;
            XDECREF(kw[i].value);
        }
        if (!ok) py.PyErr_Clear();
        if (ok) {
            c->instance = py.PyObject_Call(cls, args, kwargs);
            if (c->instance == NULL) {
                char text[MSG_MAX];
                format_exception(text, sizeof text);
                logf_(c, fmi2Error, "fmi2Instantiate: creating the slave failed: %s", text);
                ok = 0;
            } else {
                c->queue = call0(c->instance, s_get_log_queue);
                if (c->queue == NULL) py.PyErr_Clear();
                drain_log(c);
            }
        }
    }
    XDECREF(kwargs);
    XDECREF(args);
    XDECREF(cls);
    return ok;
}

static void clear_strings(Component *c) {
    for (size_t i = 0; i < c->n_strings; i++) free(c->strings[i]);
    free(c->strings);
    c->strings = NULL;
    c->n_strings = 0;
}

static void free_component(Component *c) {
    if (c == NULL) return;
    clear_strings(c);
    for (int i = 0; i < VR_CACHE; i++) free(c->cache[i].vr);
    c->magic = 0;
    free(c->name);
    free(c->guid);
    free(c->resources);
    free(c);
}

static void release_python(Component *c) {
    for (size_t i = 0; i < c->n_single; i++) XDECREF(c->single[i]);
    free(c->single);
    c->single = NULL;
    c->n_single = 0;
    if (c->instance) {
        /* an optional hook of the slave: drop its reference cycles so that it is freed now,
         * not at the interpreter's next full garbage collection */
        PyObject *release = py.PyObject_GetAttrString(c->instance, "_release");
        if (release) {
            PyObject *args = py.PyTuple_New(0);
            PyObject *r = args ? py.PyObject_Call(release, args, NULL) : NULL;
            XDECREF(r);
            XDECREF(args);
            XDECREF(release);
        }
        py.PyErr_Clear();
    }
    for (int i = 0; i < VR_CACHE; i++) {
        XDECREF(c->cache[i].tuple);
        c->cache[i].tuple = NULL;
        free(c->cache[i].vr);
        c->cache[i].vr = NULL;
        c->cache[i].n = 0;
    }
    XDECREF(c->queue);
    XDECREF(c->instance);
    c->queue = c->instance = NULL;
}

/* ------------------------------------------------------------------ FMI functions ---- */

#define COMPONENT(c_, fn)                                                        \
    Component *c = (Component *)(c_);                                            \
    if (c == NULL || c->magic != COMPONENT_MAGIC) return fmi2Error;              \
    if (c->instance == NULL) {                                                   \
        logf_(c, fmi2Error, "%s: the instance has no slave (a failed fmi2Reset)", fn); \
        return fmi2Error;                                                        \
    }

FMI2_API const char *fmi2GetTypesPlatform(void) { return "default"; }
FMI2_API const char *fmi2GetVersion(void) { return "2.0"; }

FMI2_API fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    Component *c = calloc(1, sizeof *c);
    if (c == NULL) return NULL;
    c->magic = COMPONENT_MAGIC;
    c->name = dup_str(instanceName ? instanceName : "");
    c->guid = dup_str(fmuGUID ? fmuGUID : "");
    if (functions) c->cb = *functions;
    c->logging_on = loggingOn ? 1 : 0;
    c->categories = CAT_ALL;
    c->visible = visible ? 1 : 0;
    if (c->name == NULL || c->guid == NULL) {
        free_component(c);
        return NULL;
    }
    if (functions == NULL || functions->logger == NULL)
        fprintf(stderr, "fmi2Instantiate(%s): no logger callback given; messages go to stderr\n", c->name);
    if (instanceName == NULL || *instanceName == '\0') {
        logf_(c, fmi2Error, "fmi2Instantiate: instanceName is %s; expected a name",
              instanceName ? "empty" : "NULL");
        free_component(c);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        logf_(c, fmi2Error, "fmi2Instantiate: fmuType %d requested; this FMU supports co-simulation only "
              "(fmi2CoSimulation = 1)", (int)fmuType);
        free_component(c);
        return NULL;
    }
    char folder[PATH_MAX], why[2 * PATH_MAX + 256];
    if (!resource_folder(fmuResourceLocation, folder, sizeof folder, why, sizeof why)) {
        logf_(c, fmi2Error, "fmi2Instantiate: %s", why);
        free_component(c);
        return NULL;
    }
    c->resources = dup_str(folder);
    if (c->resources == NULL || !ensure_python(c)) {
        free_component(c);
        return NULL;
    }
    PyGILState_STATE g = enter();
    int ok = intern_names() && load_bridge(c) && new_instance(c);
    if (!ok && py.PyErr_Occurred()) py_error(c, "fmi2Instantiate");
    if (ok) logf_(c, fmi2OK, "instantiated in %s", py_origin);
    if (!ok) release_python(c);
    leave(g);
    if (!ok) {
        free_component(c);
        return NULL;
    }
    return c;
}

FMI2_API void fmi2FreeInstance(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (c == NULL || c->magic != COMPONENT_MAGIC) return;
    PyGILState_STATE g = enter();
    drain_log(c);
    release_python(c);
    leave(g);
    free_component(c);
}

FMI2_API fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[]) {
    Component *c = (Component *)comp;
    if (c == NULL || c->magic != COMPONENT_MAGIC) return fmi2Error;
    unsigned mask = 0;
    if (nCategories > 0 && categories == NULL) {
        logf_(c, fmi2Error, "fmi2SetDebugLogging: %zu categories but a NULL array", nCategories);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; i++) {
        unsigned bit = categories[i] ? category_bit(categories[i]) : 0;
        if (bit == 0) {
            logf_(c, fmi2Error, "fmi2SetDebugLogging: unknown log category '%s'; expected one of "
                  "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logAll",
                  categories[i] ? categories[i] : "(NULL)");
            return fmi2Error;
        }
        mask |= bit;
    }
    c->logging_on = loggingOn ? 1 : 0;
    c->categories = nCategories ? mask : CAT_ALL;
    return fmi2OK;
}

FMI2_API fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    COMPONENT(comp, "fmi2SetupExperiment");
    PyGILState_STATE g = enter();
    PyObject *t0 = py.PyFloat_FromDouble(startTime);
    PyObject *t1 = stopTimeDefined ? py.PyFloat_FromDouble(stopTime) : (py.Py_IncRef(py.None), py.None);
    PyObject *tol = toleranceDefined ? py.PyFloat_FromDouble(tolerance) : (py.Py_IncRef(py.None), py.None);
    PyObject *r = (t0 && t1 && tol) ? call3(c->instance, s_setup_experiment, t0, t1, tol) : NULL;
    fmi2Status s = r ? result_status(r) : py_error(c, "fmi2SetupExperiment");
    XDECREF(t0);
    XDECREF(t1);
    XDECREF(tol);
    XDECREF(r);
    if (s == fmi2OK || s == fmi2Warning) c->last_successful_time = startTime;
    drain_log(c);
    leave(g);
    return s;
}

static fmi2Status lifecycle(Component *c, PyObject *name, const char *fn) {
    PyGILState_STATE g = enter();
    PyObject *r = call0(c->instance, name);
    fmi2Status s = r ? result_status(r) : py_error(c, fn);
    XDECREF(r);
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    COMPONENT(comp, "fmi2EnterInitializationMode");
    return lifecycle(c, s_enter_initialization_mode, "fmi2EnterInitializationMode");
}

FMI2_API fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    COMPONENT(comp, "fmi2ExitInitializationMode");
    return lifecycle(c, s_exit_initialization_mode, "fmi2ExitInitializationMode");
}

FMI2_API fmi2Status fmi2Terminate(fmi2Component comp) {
    COMPONENT(comp, "fmi2Terminate");
    return lifecycle(c, s_terminate, "fmi2Terminate");
}

FMI2_API fmi2Status fmi2Reset(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (c == NULL || c->magic != COMPONENT_MAGIC) return fmi2Error;
    PyGILState_STATE g = enter();
    drain_log(c);
    release_python(c);
    int ok = new_instance(c);
    c->last_successful_time = 0.0;
    leave(g);
    return ok ? fmi2OK : fmi2Error;
}

/* ---- get/set ---- */

#define CHECK_ARRAYS(fn, vr, nvr, values)                                                 \
    if (nvr > 0 && (vr == NULL || values == NULL)) {                                      \
        logf_(c, fmi2Error, "%s: %zu value references but a NULL %s array", fn, nvr,      \
              vr == NULL ? "value reference" : "value");                                  \
        return fmi2Error;                                                                 \
    }                                                                                     \
    if (nvr == 0) return fmi2OK;

typedef enum { K_REAL, K_INTEGER, K_BOOLEAN, K_STRING } Kind;

/* Call get_<kind>(vrs): a sequence of nvr values (new reference), or NULL with the error
 * logged (*s set). */
static PyObject *get_values(Component *c, PyObject *name, const fmi2ValueReference vr[], size_t nvr,
                            const char *fn, fmi2Status *s) {
    PyObject *vrs = vr_tuple(c, vr, nvr);
    PyObject *r = vrs ? call1(c->instance, name, vrs) : NULL;
    XDECREF(vrs);
    if (r == NULL) {
        *s = py_error(c, fn);
        return NULL;
    }
    Py_ssize_t n = py.PySequence_Size(r);
    if (n != (Py_ssize_t)nvr) {
        if (n < 0) py.PyErr_Clear();
        logf_(c, fmi2Error, "%s: the slave returned %zd values for %zu value references", fn, n, nvr);
        XDECREF(r);
        *s = fmi2Error;
        return NULL;
    }
    return r;
}

FMI2_API fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    COMPONENT(comp, "fmi2GetReal");
    CHECK_ARRAYS("fmi2GetReal", vr, nvr, value);
    PyGILState_STATE g = enter();
    fmi2Status s = fmi2OK;
    PyObject *r = get_values(c, s_get_real, vr, nvr, "fmi2GetReal", &s);
    if (r) {
        for (size_t i = 0; i < nvr; i++) {
            PyObject *item = py.PySequence_GetItem(r, (Py_ssize_t)i);
            double v = item ? py.PyFloat_AsDouble(item) : -1.0;
            XDECREF(item);
            if (v == -1.0 && py.PyErr_Occurred()) {
                s = py_error(c, "fmi2GetReal (a value that is not a number)");
                break;
            }
            value[i] = v;
        }
    }
    XDECREF(r);
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Integer value[]) {
    COMPONENT(comp, "fmi2GetInteger");
    CHECK_ARRAYS("fmi2GetInteger", vr, nvr, value);
    PyGILState_STATE g = enter();
    fmi2Status s = fmi2OK;
    PyObject *r = get_values(c, s_get_integer, vr, nvr, "fmi2GetInteger", &s);
    if (r) {
        for (size_t i = 0; i < nvr; i++) {
            PyObject *item = py.PySequence_GetItem(r, (Py_ssize_t)i);
            long v = item ? py.PyLong_AsLong(item) : -1;
            XDECREF(item);
            if ((v == -1 && py.PyErr_Occurred()) || v < INT32_MIN || v > INT32_MAX) {
                if (py.PyErr_Occurred()) s = py_error(c, "fmi2GetInteger");
                else {
                    logf_(c, fmi2Error, "fmi2GetInteger: value %ld of value reference %u is outside int32", v, vr[i]);
                    s = fmi2Error;
                }
                break;
            }
            value[i] = (fmi2Integer)v;
        }
    }
    XDECREF(r);
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Boolean value[]) {
    COMPONENT(comp, "fmi2GetBoolean");
    CHECK_ARRAYS("fmi2GetBoolean", vr, nvr, value);
    PyGILState_STATE g = enter();
    fmi2Status s = fmi2OK;
    PyObject *r = get_values(c, s_get_boolean, vr, nvr, "fmi2GetBoolean", &s);
    if (r) {
        for (size_t i = 0; i < nvr; i++) {
            PyObject *item = py.PySequence_GetItem(r, (Py_ssize_t)i);
            int v = item ? py.PyObject_IsTrue(item) : -1;
            XDECREF(item);
            if (v < 0) {
                s = py_error(c, "fmi2GetBoolean");
                break;
            }
            value[i] = v ? fmi2True : fmi2False;
        }
    }
    XDECREF(r);
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                fmi2String value[]) {
    COMPONENT(comp, "fmi2GetString");
    CHECK_ARRAYS("fmi2GetString", vr, nvr, value);
    PyGILState_STATE g = enter();
    clear_strings(c);
    fmi2Status s = fmi2OK;
    PyObject *r = get_values(c, s_get_string, vr, nvr, "fmi2GetString", &s);
    if (r) {
        c->strings = calloc(nvr, sizeof *c->strings);
        c->n_strings = c->strings ? nvr : 0;
        for (size_t i = 0; i < nvr && c->strings; i++) {
            PyObject *item = py.PySequence_GetItem(r, (Py_ssize_t)i);
            PyObject *str = item ? py.PyObject_Str(item) : NULL;
            const char *u = str ? py.PyUnicode_AsUTF8AndSize(str, NULL) : NULL;
            if (u) c->strings[i] = dup_str(u);
            XDECREF(str);
            XDECREF(item);
            if (u == NULL || c->strings[i] == NULL) {
                s = py.PyErr_Occurred() ? py_error(c, "fmi2GetString") : fmi2Error;
                break;
            }
            value[i] = c->strings[i];
        }
        if (c->strings == NULL) s = fmi2Error;
    }
    XDECREF(r);
    drain_log(c);
    leave(g);
    return s;
}

/* set_<kind>(vrs, values) with `values` a new tuple (reference stolen). */
static fmi2Status set_values(Component *c, PyObject *name, const fmi2ValueReference vr[], size_t nvr,
                             PyObject *values, const char *fn) {
    fmi2Status s;
    PyObject *vrs = values ? vr_tuple(c, vr, nvr) : NULL;
    PyObject *r = vrs ? call2(c->instance, name, vrs, values) : NULL;
    s = r ? result_status(r) : py_error(c, fn);
    XDECREF(r);
    XDECREF(vrs);
    XDECREF(values);
    drain_log(c);
    return s;
}

FMI2_API fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Real value[]) {
    COMPONENT(comp, "fmi2SetReal");
    CHECK_ARRAYS("fmi2SetReal", vr, nvr, value);
    PyGILState_STATE g = enter();
    PyObject *t = py.PyTuple_New((Py_ssize_t)nvr);
    for (size_t i = 0; t && i < nvr; i++) {
        PyObject *v = py.PyFloat_FromDouble(value[i]);
        if (v == NULL || py.PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            XDECREF(t);
            t = NULL;
        }
    }
    fmi2Status s = set_values(c, s_set_real, vr, nvr, t, "fmi2SetReal");
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[]) {
    COMPONENT(comp, "fmi2SetInteger");
    CHECK_ARRAYS("fmi2SetInteger", vr, nvr, value);
    PyGILState_STATE g = enter();
    PyObject *t = py.PyTuple_New((Py_ssize_t)nvr);
    for (size_t i = 0; t && i < nvr; i++) {
        PyObject *v = py.PyLong_FromLong(value[i]);
        if (v == NULL || py.PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            XDECREF(t);
            t = NULL;
        }
    }
    fmi2Status s = set_values(c, s_set_integer, vr, nvr, t, "fmi2SetInteger");
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean value[]) {
    COMPONENT(comp, "fmi2SetBoolean");
    CHECK_ARRAYS("fmi2SetBoolean", vr, nvr, value);
    PyGILState_STATE g = enter();
    PyObject *t = py.PyTuple_New((Py_ssize_t)nvr);
    for (size_t i = 0; t && i < nvr; i++) {
        PyObject *v = py.PyBool_FromLong(value[i] != fmi2False);
        if (v == NULL || py.PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            XDECREF(t);
            t = NULL;
        }
    }
    fmi2Status s = set_values(c, s_set_boolean, vr, nvr, t, "fmi2SetBoolean");
    leave(g);
    return s;
}

/* Offset of the first byte that is not valid UTF-8, or -1. */
static long utf8_error(const unsigned char *s) {
    const unsigned char *p = s;
    while (*p) {
        int n = *p < 0x80 ? 0 : (*p >> 5) == 0x6 ? 1 : (*p >> 4) == 0xE ? 2 : (*p >> 3) == 0x1E ? 3 : -1;
        if (n < 0 || (n == 1 && *p < 0xC2) || (n == 3 && *p > 0xF4)) return (long)(p - s);
        for (int k = 1; k <= n; k++)
            if ((p[k] & 0xC0) != 0x80) return (long)(p - s);
        if (n == 2) {
            unsigned cp = ((p[0] & 0x0Fu) << 12) | ((p[1] & 0x3Fu) << 6) | (p[2] & 0x3Fu);
            if (cp < 0x800 || (cp >= 0xD800 && cp <= 0xDFFF)) return (long)(p - s);
        } else if (n == 3) {
            unsigned cp = ((p[0] & 0x07u) << 18) | ((p[1] & 0x3Fu) << 12) | ((p[2] & 0x3Fu) << 6) | (p[3] & 0x3Fu);
            if (cp < 0x10000 || cp > 0x10FFFF) return (long)(p - s);
        }
        p += n + 1;
    }
    return -1;
}

FMI2_API fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                const fmi2String value[]) {
    COMPONENT(comp, "fmi2SetString");
    CHECK_ARRAYS("fmi2SetString", vr, nvr, value);
    for (size_t i = 0; i < nvr; i++) {
        if (value[i] == NULL) {
            logf_(c, fmi2Error, "fmi2SetString: value %zu (value reference %u) is a NULL pointer; "
                  "nothing was set", i, vr[i]);
            return fmi2Error;
        }
        long bad = utf8_error((const unsigned char *)value[i]);
        if (bad >= 0) {
            logf_(c, fmi2Error, "fmi2SetString: value %zu (value reference %u) is not valid UTF-8 "
                  "(byte 0x%02X at offset %ld); nothing was set", i, vr[i],
                  (unsigned)(unsigned char)value[i][bad], bad);
            return fmi2Error;
        }
    }
    PyGILState_STATE g = enter();
    PyObject *t = py.PyTuple_New((Py_ssize_t)nvr);
    for (size_t i = 0; t && i < nvr; i++) {
        PyObject *v = py.PyUnicode_DecodeUTF8(value[i], (Py_ssize_t)strlen(value[i]), "strict");
        if (v == NULL || py.PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            XDECREF(t);
            t = NULL;
        }
    }
    fmi2Status s = set_values(c, s_set_string, vr, nvr, t, "fmi2SetString");
    leave(g);
    return s;
}

/* ---- stepping ---- */

FMI2_API fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                             fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    COMPONENT(comp, "fmi2DoStep");
    PyGILState_STATE g = enter();
    PyObject *t = py.PyFloat_FromDouble(currentCommunicationPoint);
    PyObject *h = py.PyFloat_FromDouble(communicationStepSize);
    PyObject *r = (t && h) ? call2(c->instance, s_do_step, t, h) : NULL;
    fmi2Status s;
    /* pythonfmu's protocol: True (OK) or False (Discard); this binary's extension: an int
     * status (a call out of order or with bad arguments comes back as fmi2Error) */
    if (r == NULL) s = py_error(c, "fmi2DoStep");
    else if (r == py.True) s = fmi2OK;
    else if (r == py.False) s = fmi2Discard;
    else s = result_status(r);
    if (s == fmi2OK) c->last_successful_time = currentCommunicationPoint + communicationStepSize;
    XDECREF(t);
    XDECREF(h);
    XDECREF(r);
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2CancelStep(fmi2Component comp) {
    COMPONENT(comp, "fmi2CancelStep");
    logf_(c, fmi2Error, "fmi2CancelStep: doStep is never asynchronous in this FMU, there is nothing to cancel");
    return fmi2Error;
}

FMI2_API fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    COMPONENT(comp, "fmi2GetStatus");
    (void)s;
    (void)value;
    return fmi2Discard;              /* only meaningful after fmi2Pending, which this FMU never returns */
}

FMI2_API fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    COMPONENT(comp, "fmi2GetRealStatus");
    if (s == fmi2LastSuccessfulTime && value) {
        *value = c->last_successful_time;
        return fmi2OK;
    }
    return fmi2Discard;
}

FMI2_API fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    COMPONENT(comp, "fmi2GetIntegerStatus");
    (void)s;
    (void)value;
    return fmi2Discard;
}

FMI2_API fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    COMPONENT(comp, "fmi2GetBooleanStatus");
    if (s == fmi2Terminated && value) {
        *value = fmi2False;          /* the slave never asks to end the simulation */
        return fmi2OK;
    }
    return fmi2Discard;
}

FMI2_API fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    COMPONENT(comp, "fmi2GetStringStatus");
    (void)s;
    (void)value;
    return fmi2Discard;
}

FMI2_API fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[]) {
    COMPONENT(comp, "fmi2SetRealInputDerivatives");
    (void)vr; (void)nvr; (void)order; (void)value;
    logf_(c, fmi2Error, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs is false)");
    return fmi2Error;
}

FMI2_API fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[]) {
    COMPONENT(comp, "fmi2GetRealOutputDerivatives");
    (void)vr; (void)nvr; (void)order; (void)value;
    logf_(c, fmi2Error, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder is 0)");
    return fmi2Error;
}

FMI2_API fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[],
                                               size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                               size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    COMPONENT(comp, "fmi2GetDirectionalDerivative");
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    logf_(c, fmi2Error, "fmi2GetDirectionalDerivative: not supported (providesDirectionalDerivative is false)");
    return fmi2Error;
}

/* ---- FMU state ---- */

static State *as_state(Component *c, fmi2FMUstate s, const char *fn) {
    State *st = (State *)s;
    if (st == NULL || st->magic != STATE_MAGIC || st->state == NULL) {
        logf_(c, fmi2Error, "%s: %p is not an FMU state of this FMU", fn, s);
        return NULL;
    }
    return st;
}

FMI2_API fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    COMPONENT(comp, "fmi2GetFMUstate");
    if (FMUstate == NULL) {
        logf_(c, fmi2Error, "fmi2GetFMUstate: FMUstate is a NULL pointer");
        return fmi2Error;
    }
    PyGILState_STATE g = enter();
    fmi2Status s = fmi2OK;
    PyObject *r = call0(c->instance, s_get_fmu_state);
    if (r == NULL) s = py_error(c, "fmi2GetFMUstate");
    else {
        State *st = (State *)*FMUstate;
        if (st != NULL && st->magic == STATE_MAGIC) {       /* overwrite a state given back */
            XDECREF(st->state);
            XDECREF(st->bytes);
            st->bytes = NULL;
            st->state = r;
        } else {
            st = calloc(1, sizeof *st);
            if (st == NULL) {
                XDECREF(r);
                logf_(c, fmi2Error, "fmi2GetFMUstate: out of memory");
                s = fmi2Error;
            } else {
                st->magic = STATE_MAGIC;
                st->state = r;
                *FMUstate = st;
            }
        }
    }
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    COMPONENT(comp, "fmi2SetFMUstate");
    State *st = as_state(c, FMUstate, "fmi2SetFMUstate");
    if (st == NULL) return fmi2Error;
    PyGILState_STATE g = enter();
    PyObject *r = call1(c->instance, s_set_fmu_state, st->state);
    fmi2Status s = r ? result_status(r) : py_error(c, "fmi2SetFMUstate");
    XDECREF(r);
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    COMPONENT(comp, "fmi2FreeFMUstate");
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    State *st = as_state(c, *FMUstate, "fmi2FreeFMUstate");
    if (st == NULL) return fmi2Error;
    PyGILState_STATE g = enter();
    XDECREF(st->state);
    XDECREF(st->bytes);
    leave(g);
    st->magic = 0;
    free(st);
    *FMUstate = NULL;
    return fmi2OK;
}

static PyObject *state_bytes(Component *c, State *st, const char *fn) {
    if (st->bytes) return st->bytes;
    PyObject *r = call1(c->instance, s_to_bytes, st->state);
    if (r == NULL) {
        py_error(c, fn);
        return NULL;
    }
    char *data;
    Py_ssize_t n;
    if (py.PyBytes_AsStringAndSize(r, &data, &n) != 0) {
        XDECREF(r);
        py_error(c, fn);
        return NULL;
    }
    st->bytes = r;
    return r;
}

FMI2_API fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size) {
    COMPONENT(comp, "fmi2SerializedFMUstateSize");
    State *st = as_state(c, FMUstate, "fmi2SerializedFMUstateSize");
    if (st == NULL || size == NULL) return fmi2Error;
    PyGILState_STATE g = enter();
    PyObject *b = state_bytes(c, st, "fmi2SerializedFMUstateSize");
    fmi2Status s = fmi2Error;
    char *data;
    Py_ssize_t n;
    if (b && py.PyBytes_AsStringAndSize(b, &data, &n) == 0) {
        *size = (size_t)n;
        s = n > 0 ? fmi2OK : fmi2Error;
        if (n == 0) logf_(c, fmi2Error, "fmi2SerializedFMUstateSize: the state cannot be serialized");
    }
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                        size_t size) {
    COMPONENT(comp, "fmi2SerializeFMUstate");
    State *st = as_state(c, FMUstate, "fmi2SerializeFMUstate");
    if (st == NULL) return fmi2Error;
    if (serializedState == NULL && size > 0) {
        logf_(c, fmi2Error, "fmi2SerializeFMUstate: NULL buffer");
        return fmi2Error;
    }
    PyGILState_STATE g = enter();
    PyObject *b = state_bytes(c, st, "fmi2SerializeFMUstate");
    fmi2Status s = fmi2Error;
    char *data;
    Py_ssize_t n;
    if (b && py.PyBytes_AsStringAndSize(b, &data, &n) == 0) {
        if ((size_t)n > size)
            logf_(c, fmi2Error, "fmi2SerializeFMUstate: the buffer has %zu bytes, the state needs %zd "
                  "(fmi2SerializedFMUstateSize)", size, n);
        else {
            memcpy(serializedState, data, (size_t)n);
            s = fmi2OK;
        }
    }
    drain_log(c);
    leave(g);
    return s;
}

FMI2_API fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                          fmi2FMUstate *FMUstate) {
    COMPONENT(comp, "fmi2DeSerializeFMUstate");
    if (FMUstate == NULL || (serializedState == NULL && size > 0)) {
        logf_(c, fmi2Error, "fmi2DeSerializeFMUstate: NULL %s", FMUstate == NULL ? "FMUstate pointer" : "buffer");
        return fmi2Error;
    }
    PyGILState_STATE g = enter();
    fmi2Status s = fmi2OK;
    PyObject *b = py.PyBytes_FromStringAndSize(serializedState ? serializedState : "", (Py_ssize_t)size);
    PyObject *r = b ? call1(c->instance, s_from_bytes, b) : NULL;
    XDECREF(b);
    PyObject *rejection = r ? py.PyObject_GetAttrString(r, "fmi_rejection") : NULL;
    if (r && rejection == NULL) py.PyErr_Clear();
    if (rejection && rejection != py.None) {
        /* the slave's way of saying "not a state of mine" without raising */
        PyObject *text = py.PyObject_Str(rejection);
        const char *t = text ? py.PyUnicode_AsUTF8AndSize(text, NULL) : NULL;
        if (t == NULL) py.PyErr_Clear();
        logf_(c, fmi2Error, "fmi2DeSerializeFMUstate: the %zu bytes are not a state of this FMU: %s", size,
              t ? t : "rejected");
        XDECREF(text);
        XDECREF(r);
        r = NULL;
        s = fmi2Error;
    } else if (r == NULL) s = py_error(c, "fmi2DeSerializeFMUstate");
    XDECREF(rejection);
    if (r == NULL) {
        /* nothing more */
    } else {
        State *st = (State *)*FMUstate;
        if (st != NULL && st->magic == STATE_MAGIC) {
            XDECREF(st->state);
            XDECREF(st->bytes);
            st->bytes = NULL;
            st->state = r;
        } else {
            st = calloc(1, sizeof *st);
            if (st == NULL) {
                XDECREF(r);
                s = fmi2Error;
            } else {
                st->magic = STATE_MAGIC;
                st->state = r;
                *FMUstate = st;
            }
        }
    }
    drain_log(c);
    leave(g);
    return s;
}
