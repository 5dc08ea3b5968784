"""Describe a Python interpreter for the FMUs' binary: can it run them, and how is it embedded?

Run as a script by the FMU binary (``<python> python-probe.py [module ...]``) on each candidate
interpreter before it embeds one into a host process that has none, and by the FMU build for
the interpreter it records. Prints one ``key value`` line per fact::

    pfc-python-probe 1
    executable /usr/bin/python3.11        # sys.executable
    version 3.11.7
    hexversion 51054576
    implementation cpython
    library /usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0   (or: library-missing <reason>)
    prefix /path                          # sys.prefix (a virtual environment's own folder)
    base_prefix /path
    stdlib /usr/lib/python3.11
    path /usr/lib/python3.11              # sys.path, one line per entry
    missing numpy                         # a module named on the command line that is not found
    end

It must run on any Python 3 (it is how an old one is recognised and refused), so it uses
only what Python 3.4 already had. `find_libpython` is also the `fmu-env` command's.
"""

import os
import sys
import sysconfig

FORMAT = 1


def find_libpython():
    """Path of this interpreter's shared libpython (libpython3.X.so.1.0), or None.

    The soname first (what the dynamic linker wants), in LIBDIR, <base_prefix>/lib, LIBPL;
    a static build (LDLIBRARY libpython3.X.a) has none.
    """
    dirs = [d for d in (sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib"),
                        sysconfig.get_config_var("LIBPL")) if d]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        dirs += [os.path.join("/usr/lib", multiarch), os.path.join("/lib", multiarch)]
    for var in ("INSTSONAME", "LDLIBRARY"):
        name = sysconfig.get_config_var(var)
        if not name or not (".so" in name or name.endswith(".dylib")):
            continue
        for d in dirs:
            path = os.path.join(d, name)
            if os.path.isfile(path):
                return os.path.realpath(path)
    return None


def _module_found(name):
    import importlib.util
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def describe(modules=()):
    """The probe's lines for this interpreter (a list of str)."""
    lines = ["pfc-python-probe %d" % FORMAT,
             "executable " + (sys.executable or ""),
             "version %d.%d.%d" % sys.version_info[:3],
             "hexversion %d" % sys.hexversion,
             "implementation " + sys.implementation.name]
    lib = find_libpython()
    if lib is not None:
        lines.append("library " + lib)
    else:
        lines.append("library-missing no shared libpython (Py_ENABLE_SHARED = %s, LDLIBRARY = %s): "
                     "a Python built with --enable-shared is needed to embed it"
                     % (sysconfig.get_config_var("Py_ENABLE_SHARED"),
                        sysconfig.get_config_var("LDLIBRARY")))
    lines += ["prefix " + sys.prefix, "base_prefix " + sys.base_prefix,
              "stdlib " + (sysconfig.get_path("stdlib") or "")]
    here = os.path.dirname(os.path.abspath(__file__)) if "__file__" in globals() else None
    for entry in sys.path:
        if entry and "\n" not in entry and os.path.abspath(entry) != here:
            lines.append("path " + entry)
    for name in modules:
        if not _module_found(name):
            lines.append("missing " + name)
    lines.append("end")
    return lines


def main(argv):
    sys.stdout.write("\n".join(describe(argv[1:])) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
