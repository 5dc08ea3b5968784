/*
 * host_common.h - what the test hosts host.c (FMI 2.0) and host3.c (FMI 3.0) both ask of the
 * process they run in: the Python thread state of the calling thread, and the resident memory.
 */
#ifndef PFC_HOST_COMMON_H
#define PFC_HOST_COMMON_H

#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The Python thread state this thread gets (libpython is global once the FMU started it), or -1
 * where no Python runs in the process. */
static inline long long python_thread_state_id(void) {
    int (*ensure)(void) = dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = dlsym(RTLD_DEFAULT, "PyGILState_Release");
    void *(*get)(void) = dlsym(RTLD_DEFAULT, "PyThreadState_Get");
    unsigned long long (*id)(void *) = dlsym(RTLD_DEFAULT, "PyThreadState_GetID");
    if (!ensure || !release || !get || !id) return -1;
    int g = ensure();
    long long v = (long long)id(get());
    release(g);
    return v;
}

/* The resident memory of this process [kB] (/proc/self/status), or -1. */
static inline long rss_kb(void) {
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (strncmp(line, "VmRSS:", 6) == 0) kb = strtol(line + 6, NULL, 10);
    if (f) fclose(f);
    return kb;
}

#endif
