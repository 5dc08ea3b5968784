# cython: language_level=3, boundscheck=False, wraparound=False
"""The master's per-step FMI calls made from C: fmi2SetReal / fmi2GetReal / fmi2DoStep (and
fmi3SetFloat64 / fmi3GetFloat64 / fmi3DoStep) through the function pointers of the library
fmpy loaded, with the value references and the buffers in C arrays built once; and the row
the master records every output instant (`store_row`, for either backend).

An optional speed-up of `master.FMUUnit`'s ctypes calls (ctypes converts its arguments and
goes through libffi on every call): the same calls with the same arguments, so the same
results. Compiled at install where a C compiler is; without it, or where this binary is older
than this file (`models.compiled.is_current`), the master makes the calls through ctypes.

The calls hold the GIL. The FMI functions are called from the thread that runs the master, as
through ctypes; an FMU that runs Python (ours, pythonfmu's) takes the GIL with
PyGILState_Ensure, which a thread that holds it passes at once.
"""

from libc.stdlib cimport calloc, free, malloc
from libc.stdint cimport int32_t, int64_t, uintptr_t

ctypedef int (*fmi2_set_real_t)(void *, const unsigned int *, size_t, const double *) noexcept
ctypedef int (*fmi2_get_real_t)(void *, const unsigned int *, size_t, double *) noexcept
ctypedef int (*fmi2_do_step_t)(void *, double, double, int) noexcept
ctypedef int (*fmi3_set_float64_t)(void *, const unsigned int *, size_t, const double *, size_t) noexcept
ctypedef int (*fmi3_get_float64_t)(void *, const unsigned int *, size_t, double *, size_t) noexcept
ctypedef int (*fmi3_get_boolean_t)(void *, const unsigned int *, size_t, unsigned char *, size_t) noexcept
ctypedef int (*fmi3_get_int32_t)(void *, const unsigned int *, size_t, int32_t *, size_t) noexcept
ctypedef int (*fmi3_get_int64_t)(void *, const unsigned int *, size_t, int64_t *, size_t) noexcept
# fmi3Boolean is C's bool, one byte
ctypedef int (*fmi3_do_step_t)(void *, double, double, unsigned char, unsigned char *, unsigned char *,
                              unsigned char *, double *) noexcept


cdef class _Refs:
    """Value references and a buffer of doubles for them."""
    cdef unsigned int *vr
    cdef double *buf
    cdef size_t n

    def __cinit__(self, vrs):
        cdef size_t i
        self.n = len(vrs)
        self.vr = <unsigned int *>malloc((self.n or 1) * sizeof(unsigned int))
        self.buf = <double *>malloc((self.n or 1) * sizeof(double))
        if self.vr == NULL or self.buf == NULL:
            raise MemoryError()
        for i in range(self.n):
            self.vr[i] = <unsigned int>vrs[i]

    def __dealloc__(self):
        free(self.vr)
        free(self.buf)


cdef class FmiCalls:
    """One FMU instance's batched calls: set_inputs(values), do_step(t, h), get_outputs(),
    get_fast(); a status above fmi2Warning / fmi3Warning calls on_error(function name, status),
    which raises, and an fmi3DoStep that asks to terminate calls on_terminate()."""
    cdef void *comp
    cdef int fmi3
    cdef void *set_fn
    cdef void *get_fn
    cdef void *step_fn
    cdef _Refs inputs
    cdef _Refs outputs
    cdef _Refs fast
    cdef object on_error
    cdef object on_terminate
    cdef unsigned char event, terminate, early
    cdef double last

    def __cinit__(self, int fmi_version, uintptr_t component, uintptr_t set_fn, uintptr_t get_fn,
                  uintptr_t step_fn, inputs, outputs, on_error, on_terminate=None):
        if fmi_version not in (2, 3):
            raise ValueError(f"fmi_version = {fmi_version!r}; expected 2 or 3")
        if not (component and set_fn and get_fn and step_fn):
            raise ValueError("a null component or function pointer")
        self.fmi3 = fmi_version == 3
        self.comp = <void *>component
        self.set_fn, self.get_fn, self.step_fn = <void *>set_fn, <void *>get_fn, <void *>step_fn
        self.inputs, self.outputs, self.fast = _Refs(inputs), _Refs(outputs), _Refs(())
        self.on_error, self.on_terminate = on_error, on_terminate

    def bind_fast(self, vrs):
        self.fast = _Refs(vrs)

    def set_inputs(self, values):
        cdef _Refs r = self.inputs
        cdef size_t i
        cdef int s
        if <size_t>len(values) != r.n:
            raise ValueError(f"{len(values)} values for {r.n} inputs")
        for i in range(r.n):
            r.buf[i] = values[i]
        if self.fmi3:
            s = (<fmi3_set_float64_t>self.set_fn)(self.comp, r.vr, r.n, r.buf, r.n)
        else:
            s = (<fmi2_set_real_t>self.set_fn)(self.comp, r.vr, r.n, r.buf)
        if s > 1:
            self.on_error("fmi3SetFloat64" if self.fmi3 else "fmi2SetReal", s)

    def do_step(self, double t, double h):
        cdef int s
        if self.fmi3:
            self.terminate = 0
            s = (<fmi3_do_step_t>self.step_fn)(self.comp, t, h, 1, &self.event, &self.terminate,
                                               &self.early, &self.last)
        else:
            s = (<fmi2_do_step_t>self.step_fn)(self.comp, t, h, 1)
        if s > 1:
            self.on_error("fmi3DoStep" if self.fmi3 else "fmi2DoStep", s)
        if self.terminate and self.on_terminate is not None:
            self.on_terminate()

    cdef list _get(self, _Refs r):
        cdef size_t i
        cdef int s
        if self.fmi3:
            s = (<fmi3_get_float64_t>self.get_fn)(self.comp, r.vr, r.n, r.buf, r.n)
        else:
            s = (<fmi2_get_real_t>self.get_fn)(self.comp, r.vr, r.n, r.buf)
        if s > 1:
            self.on_error("fmi3GetFloat64" if self.fmi3 else "fmi2GetReal", s)
        return [r.buf[i] for i in range(r.n)]

    def get_outputs(self):
        return self._get(self.outputs)

    def get_fast(self):
        return self._get(self.fast)


# the FMI 3.0 types an output can have, for Fmi3Reader (an Enumeration is read as Int64)
_KINDS = {"fmi3GetFloat64": 0, "fmi3GetBoolean": 1, "fmi3GetInt32": 2, "fmi3GetInt64": 3}

cdef struct _Group:
    int kind
    void *fn
    unsigned int *vr
    Py_ssize_t *pos
    void *buf
    size_t n


cdef class Fmi3Reader:
    """Outputs of several FMI 3.0 types read as floats, one call per type (what an FMI 3.0 get
    takes), in the order of `names`: groups [(function name, function pointer, value references,
    positions in the result)]; True = 1.0, an Int32 or an Enumeration's item number as it is."""
    cdef void *comp
    cdef _Group *groups
    cdef Py_ssize_t n_groups, n_total
    cdef object on_error
    cdef list names

    def __cinit__(self, uintptr_t component, Py_ssize_t n_total, groups, on_error):
        cdef Py_ssize_t g, i, n
        if not component:
            raise ValueError("a null component pointer")
        self.comp = <void *>component
        self.n_total, self.on_error, self.names = n_total, on_error, []
        self.n_groups = len(groups)
        self.groups = <_Group *>calloc(self.n_groups or 1, sizeof(_Group))
        if self.groups == NULL:
            raise MemoryError()
        for g, (name, fn, vrs, positions) in enumerate(groups):
            n = len(vrs)
            if name not in _KINDS or not fn or len(positions) != n:
                raise ValueError(f"group {name!r}: expected one of {sorted(_KINDS)} with a function and "
                                 f"a position per value reference")
            self.names.append(name)
            self.groups[g].kind, self.groups[g].fn, self.groups[g].n = _KINDS[name], <void *><uintptr_t>fn, n
            self.groups[g].vr = <unsigned int *>malloc((n or 1) * sizeof(unsigned int))
            self.groups[g].pos = <Py_ssize_t *>malloc((n or 1) * sizeof(Py_ssize_t))
            self.groups[g].buf = malloc((n or 1) * 8)
            if self.groups[g].vr == NULL or self.groups[g].pos == NULL or self.groups[g].buf == NULL:
                raise MemoryError()
            for i in range(n):
                if not 0 <= positions[i] < n_total:
                    raise ValueError(f"position {positions[i]} outside the {n_total} outputs")
                self.groups[g].vr[i] = <unsigned int>vrs[i]
                self.groups[g].pos[i] = positions[i]

    def __dealloc__(self):
        cdef Py_ssize_t g
        if self.groups != NULL:
            for g in range(self.n_groups):
                free(self.groups[g].vr)
                free(self.groups[g].pos)
                free(self.groups[g].buf)
            free(self.groups)

    def read(self):
        cdef Py_ssize_t g, i
        cdef _Group *G
        cdef int s
        cdef list out = [0.0] * self.n_total
        for g in range(self.n_groups):
            G = &self.groups[g]
            if G.kind == 0:
                s = (<fmi3_get_float64_t>G.fn)(self.comp, G.vr, G.n, <double *>G.buf, G.n)
            elif G.kind == 1:
                s = (<fmi3_get_boolean_t>G.fn)(self.comp, G.vr, G.n, <unsigned char *>G.buf, G.n)
            elif G.kind == 2:
                s = (<fmi3_get_int32_t>G.fn)(self.comp, G.vr, G.n, <int32_t *>G.buf, G.n)
            else:
                s = (<fmi3_get_int64_t>G.fn)(self.comp, G.vr, G.n, <int64_t *>G.buf, G.n)
            if s > 1:
                self.on_error(self.names[g], s)
            for i in range(<Py_ssize_t>G.n):
                if G.kind == 0:
                    out[G.pos[i]] = (<double *>G.buf)[i]
                elif G.kind == 1:
                    out[G.pos[i]] = 1.0 if (<unsigned char *>G.buf)[i] else 0.0
                elif G.kind == 2:
                    out[G.pos[i]] = <double>(<int32_t *>G.buf)[i]
                else:
                    out[G.pos[i]] = <double>(<int64_t *>G.buf)[i]
        return out


def store_row(double[:, ::1] rows, Py_ssize_t i, list first, list rest):
    """rows[i] = first followed by rest: the master's recording of a row, each value converted
    to a double as numpy's assignment converts it (a value that is not a number raises
    TypeError), without numpy's inspection of the lists."""
    cdef Py_ssize_t j, n = len(first), m = len(rest)
    if not 0 <= i < rows.shape[0] or n + m > rows.shape[1]:
        raise IndexError(f"row {i} of {n} + {m} values does not fit a buffer of shape "
                         f"({rows.shape[0]}, {rows.shape[1]})")
    for j in range(n):
        rows[i, j] = first[j]
    for j in range(m):
        rows[i, n + j] = rest[j]
