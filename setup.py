"""Build hook: compile the model core `models/eq4.py` with Cython when possible.

Everything else is declared in pyproject.toml. The compiled module is an optional
speed-up built from the same Python source; if Cython or a C compiler is missing, or
PARAFOIL_COSIM_PURE_PYTHON=1 is set, the package installs and runs as plain Python.
"""

import hashlib
import os
from pathlib import Path

from setuptools import Extension, setup

HERE = Path(__file__).resolve().parent

ext_modules = []
if os.environ.get("PARAFOIL_COSIM_PURE_PYTHON", "") not in ("1", "true", "yes"):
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

setup(ext_modules=ext_modules)
