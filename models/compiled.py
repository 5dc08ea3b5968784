"""Which modules the installation compiles, and the guard that keeps a stale binary from
shadowing its edited source.

The modules listed here are compiled by Cython at install time (setup.py), each from its own
Python source, when Cython and a C compiler are there: the `TYPED` ones with their type
annotations (C doubles), the others as they are (the interpreter's objects, with the call and
attribute overhead of the per-step code compiled away). The source is the one truth; the
binary is an optional speed-up of it, and the arithmetic is the same IEEE arithmetic either
way.

Python imports an extension module before a source file of the same name. Each binary is
therefore stamped at build time with the SHA-256 of the source it was compiled from
(``<name>.compiled-from`` beside it), and `guard` puts a finder in front of the import system
that loads the source instead whenever the source no longer has that digest (a source edited
since the install, or a copy of the package with an edited file). The finder works on the
package's own name, so it serves the copies of `models` that the FMUs bundle under names of
their own as well, and keeps such a copy's binaries out of the host's module names. (So that
a copy imports its own modules and not the host's, setup.py builds the binaries with imports
resolved relative to the module's own package, as in Python.)
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from pathlib import Path

# the per-step code of every unit: compiled in this package when the build can
MODELS = ("eq4", "input_ranges", "errors", "numerics", "dynamics", "atmosphere", "turbulence", "wind",
          "integrators", "actuators", "controller", "guidance", "sensors", "components", "sensors_component",
          "parawing", "parawing_component", "parawing_control", "landing_site")
# of these, the ones written for the compiler: their annotations are C types (the others are
# compiled as the Python they are, their annotations documentation)
TYPED = ("eq4", "input_ranges")
# the FMUs' adapter base, fmus/common.py, compiled into this package's folder under the name it
# has inside every FMU (the build writes its text there as `fmu_common.py`); the FMI 3.0 FMUs
# carry a text of their own (FMI_VERSION = 3) and run it as Python
ADAPTER = "fmu_common"
ADAPTER_SOURCE = ("fmus", "common")
# the master's stepping loop (orchestration package)
ORCHESTRATION = ("master",)
# written for the compiler only (a .pyx, no Python source): the master's FMI calls from C; the
# master uses it only while it is current, else its ctypes calls
ORCHESTRATION_PYX = ("fmi_calls",)
# compiled with profile-guided optimisation where the compiler is GCC (setup.py), profiled on the
# flights of orchestration/profile_flights.py, which run these modules on the direct backend (the
# FMU adapter and the master's FMI calls do not run there: they are compiled without a profile)
PROFILED = MODELS + ORCHESTRATION

STAMP_SUFFIX = ".compiled-from"
# the packages the binaries are compiled as (setup.py)
COMPILED_AS = {"models": "parafoil_cosim.models", "orchestration": "parafoil_cosim.orchestration"}


def source_digest(source: Path) -> str:
    return hashlib.sha256(source.read_bytes()).hexdigest()


def is_current(source: Path) -> bool:
    """Whether the binary beside `source` was compiled from this very text."""
    try:
        built_from = source.with_suffix(STAMP_SUFFIX).read_text(encoding="ascii").strip()
        return source_digest(source) == built_from
    except OSError:
        return False


def binary_of(source: Path) -> Path | None:
    """The extension module beside `source` (e.g. eq4.cpython-311-x86_64-linux-gnu.so), or None."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = source.with_name(source.stem + suffix)
        if candidate.is_file():
            return candidate
    return None


def first_holding(folders, *parts: str) -> Path | None:
    """The file `parts` (a path inside a package's folder) in the first of `folders` (a
    package's search path) that holds it, or None."""
    for folder in folders:
        candidate = Path(folder, *parts)
        if candidate.is_file():
            return candidate
    return None


def is_compiled(module) -> bool:
    """Whether an imported module runs from its binary (not from its Python source)."""
    return Path(getattr(module, "__file__", "") or "").suffix not in (".py", ".pyc", "")


class _ExtensionLoader(importlib.machinery.ExtensionFileLoader):
    """The normal extension loader, which then takes back one thing a Cython module does
    beyond it: it also enters itself in sys.modules under the name it was compiled as
    (``parafoil_cosim.models.x``), for code that looks its classes' module up by that name while
    it executes (dataclasses does). Loaded as a bundled copy (an FMU's package), that entry
    would make the host's later import of its own module return the FMU's copy."""

    def __init__(self, fullname, path, compiled_as):
        super().__init__(fullname, path)
        self.compiled_as = compiled_as

    def exec_module(self, module):
        try:
            super().exec_module(module)
        finally:
            if self.compiled_as != self.name and sys.modules.get(self.compiled_as) is module:
                del sys.modules[self.compiled_as]


class _Guard(importlib.abc.MetaPathFinder):
    """Finds the listed modules of one package: the binary while it is current (with
    `_ExtensionLoader`), the Python source when it is not; other names are left to the
    import system."""

    def __init__(self, package: str, folders, names, compiled_package: str):
        self.package, self.folders, self.names = package, folders, frozenset(names)
        self.compiled_package = compiled_package

    def find_spec(self, fullname, path=None, target=None):
        package, _, name = fullname.rpartition(".")
        if package != self.package or name not in self.names:
            return None
        # from the package's search path (the FMUs that share a package each add their copy of
        # it, and a host may delete the first)
        source = first_holding(self.folders, f"{name}.py")
        if source is None:
            return None
        binary = binary_of(source)
        if binary is None:
            return None
        if is_current(source):
            loader = _ExtensionLoader(fullname, str(binary), f"{self.compiled_package}.{name}")
            return importlib.util.spec_from_file_location(fullname, binary, loader=loader)
        warnings.warn(f"the compiled module {name} does not match {source.name} (edited since the "
                      f"build?); running the Python source instead: reinstall to recompile",
                      RuntimeWarning, stacklevel=2)
        return importlib.util.spec_from_file_location(fullname, source)

    def __repr__(self):
        return f"{type(self).__name__}({self.package!r})"


def guard(package: str, folders, names, compiled_package: str) -> None:
    """Install the import guard for `names` of `package`, whose files lie in `folders` (the
    package's own ``__path__``, a list that may grow, or one folder); the binaries were
    compiled as modules of `compiled_package`. Once per package name."""
    for finder in sys.meta_path:
        if isinstance(finder, _Guard) and finder.package == package:
            return
    if not isinstance(folders, list):
        folders = [folders]
    sys.meta_path.insert(0, _Guard(package, folders, names, compiled_package))
