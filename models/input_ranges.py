# cython: language_level=3
"""The sweep at the heart of every component's per-step input check, and of the integrator's
check of the state it reached: are these values all finite (and within their declared ranges)?

Written for the compiler, as `eq4` is: compiled at install, the values are compared as C
doubles in one loop; as plain Python (no compiler), the same loop runs with Python floats.
`components` builds each class's check around it (which inputs, their ranges, and the
message that names an offending input).
"""

try:
    import cython
except ImportError:          # Cython absent at run time (e.g. inside an FMU): plain Python
    from . import _cython_shim as cython


def within(values, lo: tuple, hi: tuple) -> bool:
    """Whether lo[i] <= values[i] <= hi[i] for every i. NaN is within no range, and an end
    of a range that is not declared is the largest finite double, so that an infinite value
    is outside too. `values` (a tuple or a list) are numbers (floats, ints, bools); the three
    have one length."""
    i: cython.Py_ssize_t
    n: cython.Py_ssize_t = len(values)
    v: cython.double
    a: cython.double
    b: cython.double
    for i in range(n):
        v = values[i]
        a = lo[i]
        b = hi[i]
        if not (a <= v <= b):
            return False
    return True


def finite(values) -> bool:
    """Whether every value (a number, of a tuple or a list) is finite: v - v is 0 exactly for a
    finite v (NaN or an infinity give NaN)."""
    i: cython.Py_ssize_t
    n: cython.Py_ssize_t = len(values)
    v: cython.double
    for i in range(n):
        v = values[i]
        if not (v - v == 0.0):
            return False
    return True
