"""Build hook: compile what is compiled, from one source each, when a C compiler is there.

* the model core `models/eq4.py`, by Cython (an optional speed-up of the same Python source);
* the FMUs' own FMI binary `fmus/native/fmi2_python.c` (fmus/native_build.py), which the FMU
  build copies into every FMU: it lets C/C++ hosts load the FMUs with no Python environment
  prepared.

Everything else is declared in pyproject.toml. If Cython or a C compiler is missing, or
PARAFOIL_COSIM_PURE_PYTHON=1 is set, the package installs and runs as plain Python, and the
FMU build falls back to pythonfmu's prebuilt binary (it says so).
"""

import hashlib
import importlib.util
import os
from pathlib import Path

from setuptools import Distribution, Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
PURE = os.environ.get("PARAFOIL_COSIM_PURE_PYTHON", "") in ("1", "true", "yes")


def _native_build():
    spec = importlib.util.spec_from_file_location("_pfc_native_build", HERE / "fmus" / "native_build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BuildExt(build_ext):
    """build_ext, then the FMI binary into the package's fmus/native folder."""

    def run(self):
        try:
            super().run()
        except Exception as exc:  # noqa: BLE001 - e.g. no compiler at all (not a CompileError)
            # the model core runs as plain Python without it (models/dynamics.py)
            print(f"warning: the compiled model core was not built ({type(exc).__name__}: {exc}); "
                  f"models/eq4.py runs as plain Python")
        if PURE:
            return
        if self.inplace:
            dest = HERE / "fmus" / "native"
        else:
            dest = Path(self.build_lib) / "parafoil_cosim" / "fmus" / "native"
        nb = _native_build()
        built, message = nb.compile_binary(dest)
        # optional, like the compiled model core: the FMU build says what it falls back to
        print(("" if built else "warning: the FMUs' FMI binary was not built: ") + message)


class BinaryDistribution(Distribution):
    """A wheel with the compiled FMI binary is platform-specific even without extensions."""

    def has_ext_modules(self):
        return not PURE


ext_modules = []
if not PURE:
    try:
        from Cython.Build import cythonize
    except ImportError:
        cythonize = None
    if cythonize is not None:
        # the compiled module is used only while eq4.py still has this content (see
        # models/dynamics.py): an edited source is never shadowed by a stale binary
        source = HERE / "models" / "eq4.py"
        (HERE / "models" / "eq4.compiled-from").write_text(
            hashlib.sha256(source.read_bytes()).hexdigest() + "\n", encoding="ascii")
        ext_modules = cythonize(
            [Extension("parafoil_cosim.models.eq4", ["models/eq4.py"], optional=True,
                       # no debug info: the binary travels inside every FMU
                       extra_compile_args=[] if os.name == "nt" else ["-O2", "-g0"])],
            build_dir="build/cython", quiet=True,
            compiler_directives={"language_level": 3})

setup(ext_modules=ext_modules, cmdclass={"build_ext": BuildExt}, distclass=BinaryDistribution)
