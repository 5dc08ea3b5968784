"""A Python FMI host with nothing but the standard library (ctypes): any python3 can run it.

    python3 ctypes_host.py LIBRARY GUID RESOURCE_URI VR STEPS

Instantiates with logging on, initializes, takes STEPS steps of 0.01 s and prints the Real
VR before and after ("start V", "end V"), every log message ("log [instance] category:
message"), and the shared libraries named libpython* mapped into this process ("mapped X").
"""

import ctypes
import sys

LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_char_p)


class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", ctypes.c_void_p), ("freeMemory", ctypes.c_void_p),
                ("stepFinished", ctypes.c_void_p), ("componentEnvironment", ctypes.c_void_p)]


def log(env, instance, status, category, message):
    print(f"log [{(instance or b'').decode()}] {(category or b'').decode()}: {(message or b'').decode()}")


def main(library, guid, uri, vr, steps):
    lib = ctypes.CDLL(library)
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                    ctypes.POINTER(Callbacks), ctypes.c_int, ctypes.c_int]
    cb = Callbacks(LOGGER(log), None, None, None, None)
    c = ctypes.c_void_p(lib.fmi2Instantiate(b"py", 1, guid.encode(), uri.encode(), ctypes.byref(cb), 0, 1))
    if not c.value:
        print("instance NULL")
        return 1
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                        ctypes.c_int, ctypes.c_double]
    assert lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert lib.fmi2EnterInitializationMode(c) == 0
    assert lib.fmi2ExitInitializationMode(c) == 0
    ref = (ctypes.c_uint * 1)(vr)
    value = (ctypes.c_double * 1)()
    assert lib.fmi2GetReal(c, ref, ctypes.c_size_t(1), value) == 0
    print("start", repr(value[0]))
    for k in range(steps):
        assert lib.fmi2DoStep(c, 0.01 * k, 0.01, 1) == 0
    assert lib.fmi2GetReal(c, ref, ctypes.c_size_t(1), value) == 0
    print("end", repr(value[0]))
    lib.fmi2Terminate(c)
    lib.fmi2FreeInstance(c)
    with open("/proc/self/maps") as maps:
        for name in sorted({line.split()[-1] for line in maps if "libpython" in line}):
            print("mapped", name)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])))
