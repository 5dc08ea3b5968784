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
    module = sys.modules.get(module_name)
    if module is None:
        module = _import_slave(resources, module_name)
    cls = getattr(module, model_identifier, None)
    if isinstance(cls, type) and hasattr(cls, "do_step"):
        return cls
    best, depth = None, -1
    for value in vars(module).values():
        if isinstance(value, type) and value.__module__ == module_name and len(value.__mro__) > depth \
                and any(_is_fmi2slave(base) for base in value.__mro__[1:]):
            best, depth = value, len(value.__mro__)
    if best is None:
        raise ImportError(f"the slave module {module_name!r} defines no class {model_identifier!r} "
                          f"and no pythonfmu Fmi2Slave subclass")
    return best


def _is_fmi2slave(cls):
    # by name: the slave may run on the FMU's own copy of pythonfmu, not the host's
    return cls.__name__ == "Fmi2Slave" and cls.__module__ == "pythonfmu.fmi2slave"


def _import_slave(resources, module_name):
    """Import the slave module from the FMU's resources folder, and leave the host as it was.

    The folder is on sys.path only while the module imports: its modules, the model package
    and the slave, have names of their own, and the package imports the rest of itself
    relatively. The folder also holds the copy of pythonfmu that pythonfmu's builder bundles
    (without its builder's binaries), which the slave imports where the host has not imported
    pythonfmu itself. Where the host has a pythonfmu of its own on its path, that copy leaves
    sys.modules again after the import (the slave keeps what it took from it), so the host's
    next `import pythonfmu` gets its own, not a copy in a folder the host may delete.
    """
    import importlib

    had_pythonfmu = "pythonfmu" in sys.modules
    sys.path.insert(0, resources)
    try:
        module = importlib.import_module(module_name)
    finally:
        try:
            sys.path.remove(resources)
        except ValueError:
            pass
    if not had_pythonfmu:
        _release_bundled_pythonfmu(resources)
    return module


def _release_bundled_pythonfmu(resources):
    from importlib.machinery import PathFinder

    mod = sys.modules.get("pythonfmu")
    where = os.path.realpath(getattr(mod, "__file__", None) or "")
    if not where.startswith(os.path.join(os.path.realpath(resources), "")):
        return                       # not the FMU's copy
    if PathFinder.find_spec("pythonfmu", sys.path) is None:
        return                       # the host has none: the copy serves any later import
    for name in [n for n in sys.modules if n == "pythonfmu" or n.startswith("pythonfmu.")]:
        del sys.modules[name]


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
