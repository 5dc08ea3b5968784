"""An explicit Python environment for C/C++ FMI importers (the `fmu-env` command).

The FMUs' own binary (fmus/native/fmi2_python.c) finds and starts a Python itself in a host
that has none, so C/C++ tools need nothing prepared. This environment is for two cases: a
user who wants to choose the interpreter explicitly (with libpython preloaded, the binary
starts that one, and Python itself reads PYTHONHOME and PYTHONPATH), and FMUs built where no
C compiler was available, which carry pythonfmu's binary: it links no libpython and uses
the interpreter already in the process. Such a C/C++ host must

* preload the shared libpython of a Python that has numpy (for the wind FMU)
  (``LD_PRELOAD=<LIBDIR>/<INSTSONAME>``, e.g. ``libpython3.11.so.1.0``), otherwise
  loading the FMU fails with ``undefined symbol: _Py_NoneStruct``;
* point the embedded interpreter at its standard library (``PYTHONHOME`` =
  ``sys.base_prefix``) and at the site-packages holding numpy
  (``PYTHONPATH``; a virtual environment is not found through PYTHONHOME);
* pass the resource location as a ``file:///...`` URI (three slashes);
* instantiate with loggingOn = true to receive the FMUs' error messages.

`host_env()` computes this for the running interpreter, `print_host_env()` prints it
as shell ``export`` lines (the `parafoil-cosim fmu-env` command).
"""

from __future__ import annotations

import os
import shlex
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, TextIO


@dataclass(frozen=True)
class HostEnv:
    """Environment variables a C/C++ host process needs for these FMUs."""

    libpython: Optional[Path]       # None: this Python has no shared libpython
    pythonhome: str
    pythonpath: tuple[str, ...]
    python_version: str

    def environ(self, base: Optional[dict] = None) -> dict:
        """A copy of `base` (default os.environ) with LD_PRELOAD, PYTHONHOME, PYTHONPATH set."""
        env = dict(os.environ if base is None else base)
        if self.libpython is None:
            raise RuntimeError(no_shared_libpython_message())
        pre = env.get("LD_PRELOAD", "")
        env["LD_PRELOAD"] = str(self.libpython) + (":" + pre if pre else "")
        env["PYTHONHOME"] = self.pythonhome
        old = env.get("PYTHONPATH", "")
        env["PYTHONPATH"] = os.pathsep.join(self.pythonpath + ((old,) if old else ()))
        return env

    def export_lines(self) -> list[str]:
        lines = [f"# Python {self.python_version}: environment for C/C++ FMI hosts running "
                 f"parafoil-cosim FMUs (pythonfmu)"]
        if self.libpython is None:
            return lines + ["# " + no_shared_libpython_message()]
        q = shlex.quote
        lines.append(f"export LD_PRELOAD={q(str(self.libpython))}${{LD_PRELOAD:+:$LD_PRELOAD}}")
        lines.append(f"export PYTHONHOME={q(self.pythonhome)}")
        lines.append(f"export PYTHONPATH={q(os.pathsep.join(self.pythonpath))}${{PYTHONPATH:+:$PYTHONPATH}}")
        lines.append("# instantiate with loggingOn = true and a resource URI file:///<unzipped FMU>/resources")
        return lines


def no_shared_libpython_message() -> str:
    return (f"this Python ({sys.executable}) is built without a shared libpython "
            f"(Py_ENABLE_SHARED = {sysconfig.get_config_var('Py_ENABLE_SHARED')}); C/C++ hosts need a "
            f"Python built with --enable-shared")


def find_libpython() -> Optional[Path]:
    """Path of this interpreter's shared libpython (libpython3.X.so.1.0), or None."""
    from .python_probe import find_libpython as find

    path = find()
    return Path(path) if path is not None else None


def _site_dirs() -> tuple[str, ...]:
    """The folder holding numpy, then this environment's site-packages."""
    dirs: list[str] = []
    for mod in ("numpy",):
        try:
            m = __import__(mod)
        except ImportError:
            continue
        dirs.append(str(Path(m.__file__).resolve().parents[1]))
    paths = sysconfig.get_paths()
    dirs += [paths["purelib"], paths["platlib"]]
    out: list[str] = []
    for d in dirs:
        if d not in out and os.path.isdir(d):
            out.append(d)
    return tuple(out)


def host_env() -> HostEnv:
    """The environment for the running interpreter."""
    return HostEnv(libpython=find_libpython(), pythonhome=sys.base_prefix, pythonpath=_site_dirs(),
                   python_version=sysconfig.get_python_version())


def print_host_env(file: Optional[TextIO] = None) -> None:
    """Print `export ...` lines for a shell that will run a C/C++ FMI host."""
    out = sys.stdout if file is None else file
    for line in host_env().export_lines():
        print(line, file=out)


def _cmd_fmu_env(args) -> int:
    print_host_env()
    return 0 if host_env().libpython is not None else 1


def add_fmu_env_subcommand(subparsers) -> None:
    """Add `fmu-env` (print the C/C++ host environment) to an argparse subparsers object."""
    p = subparsers.add_parser("fmu-env", help="print the environment C/C++ FMI hosts need",
                              description="Print shell export lines (LD_PRELOAD of libpython, "
                                          "PYTHONHOME, PYTHONPATH) with which a C/C++ FMI importer "
                                          "can run these Python FMUs. Use: eval \"$(parafoil-cosim "
                                          "fmu-env)\"")
    p.set_defaults(func=_cmd_fmu_env)
