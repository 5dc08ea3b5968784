"""The few names of Cython's pure-Python mode that the typed modules use, for when Cython is absent.

The annotations and decorators only carry types for the compiler; uncompiled they are inert.
"""

compiled = False
double = float
bint = bool
Py_ssize_t = int


def cfunc(f):
    return f


def inline(f):
    return f


def locals(**types):        # noqa: A001 - the name of Cython's decorator
    return lambda f: f


def ccall(f):
    return f


def returns(type_):
    return lambda f: f
