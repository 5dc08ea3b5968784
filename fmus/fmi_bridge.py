"""The Python half of the FMUs' own FMI binary (fmus/native/fmi2_python.c).

The build copies this file into every FMU's resources as ``pfc-fmi2-bridge.py``; the binary
executes it once per process, in a private namespace (it is never imported as a module, so
FMUs with different copies never collide), and calls the functions below for what is easier
said in Python than in C: completing the module path of an interpreter the binary started
itself, finding the slave class, and describing an exception so that the user can act on it.
The per-call paths (get/set, doStep) do not come through here.

Standard library only: it runs before anything of the FMU has been imported.
"""

import os
import sys
import traceback

#: set by `configure`: the binary started this interpreter (not a Python host's own)
EMBEDDED_BY_FMU = False
#: the environment variable naming the interpreter (the binary's, repeated for messages)
PYTHON_VARIABLE = "PARAFOIL_COSIM_FMU_PYTHON"


def configure(executable, paths):
    """Called by the binary after it started the interpreter of `executable` in a host that
    had none: complete sys.path with the probe's entries (site folders with their .pth
    files) and name the interpreter."""
    global EMBEDDED_BY_FMU
    EMBEDDED_BY_FMU = True
    import site

    known = set(sys.path)
    for entry in paths:
        if entry in known or not os.path.isdir(entry):
            continue
        if os.path.basename(entry.rstrip(os.sep)) in ("site-packages", "dist-packages"):
            site.addsitedir(entry)
        else:
            sys.path.append(entry)
        known = set(sys.path)
    if executable and os.path.isfile(executable):
        sys.executable = executable
    if not getattr(sys, "argv", None):
        sys.argv = [""]


def load_class(resources, module_name, model_identifier):
    """The slave class of the FMU whose resources folder is `resources`.

    The slave module is imported once per process (pythonfmu's own binary executes the
    script again at every instantiation); the class is the one named like the model
    identifier, else the most derived `pythonfmu.Fmi2Slave` subclass the module defines.
    """
    import importlib

    if resources not in sys.path:
        sys.path.insert(0, resources)
    module = sys.modules.get(module_name)
    if module is None:
        module = importlib.import_module(module_name)
    cls = getattr(module, model_identifier, None)
    if isinstance(cls, type) and hasattr(cls, "do_step"):
        return cls
    from pythonfmu.fmi2slave import Fmi2Slave

    best, depth = None, -1
    for value in vars(module).values():
        if isinstance(value, type) and issubclass(value, Fmi2Slave) and value is not Fmi2Slave \
                and value.__module__ == module_name and len(value.__mro__) > depth:
            best, depth = value, len(value.__mro__)
    if best is None:
        raise ImportError(f"the slave module {module_name!r} defines no class {model_identifier!r} "
                          f"and no pythonfmu Fmi2Slave subclass")
    return best


def describe(exc):
    """One paragraph for the FMU log: what went wrong, where, and for a missing module what
    to do about it."""
    text = f"{type(exc).__name__}: {exc}"
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        f = frames[-1]
        text += f" (at {os.path.basename(f.filename)}:{f.lineno})"
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        top = exc.name.split(".")[0]
        version = "%d.%d.%d" % sys.version_info[:3]
        exe = sys.executable or "python3"
        whose = "started by the FMU" if EMBEDDED_BY_FMU else "the host's own"
        text += (f". This FMU needs the module {top!r}, which the Python running it ({exe}, {version}, "
                 f"{whose}) does not have: install it there ({exe} -m pip install {top})")
        if EMBEDDED_BY_FMU:
            text += f" or choose another interpreter with {PYTHON_VARIABLE}=/path/to/python3"
        text += "."
    return text
