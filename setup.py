"""Build hook: compile what is compiled, from one source each, when a C compiler is there.

* the model core `models/eq4.py` and the other per-step modules listed in `models/compiled.py`,
  by Cython (an optional speed-up of the same Python source), and the master's FMI calls from C
  (`orchestration/fmi_calls.pyx`, an optional speed-up of its ctypes calls);
* the FMUs' own FMI binary `fmus/native/fmi2_python.c` (fmus/native_build.py), which the FMU
  build copies into every FMU: it lets C/C++ hosts load the FMUs with no Python environment
  prepared.

Where the C compiler is GCC, the per-step modules are compiled with profile-guided
optimisation: compiled instrumented first, profiled on the flights of
`orchestration/profile_flights.py`, then compiled again with the counts. Without GCC, or
where the flights fail, or with PARAFOIL_COSIM_NO_PROFILE=1, they are compiled once, without a
profile (the build says which).

Everything else is declared in pyproject.toml. If Cython or a C compiler is missing, or
PARAFOIL_COSIM_PURE_PYTHON=1 is set, the package installs and runs as plain Python, and the
FMU build falls back to pythonfmu's prebuilt binary (it says so).
"""

import importlib.machinery
import importlib.util
import os
import shlex
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

from setuptools import Distribution, Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
PURE = os.environ.get("PARAFOIL_COSIM_PURE_PYTHON", "") in ("1", "true", "yes")
NO_PROFILE = os.environ.get("PARAFOIL_COSIM_NO_PROFILE", "") in ("1", "true", "yes")
OPTIMIZE = [] if os.name == "nt" else ["-O2", "-g0"]      # no debug info: the binaries travel inside every FMU
# the modules written for the compiler (models/compiled.py TYPED: arithmetic on C doubles) at -O3,
# which makes their C faster (a campaign's step by a few per cent) at no measurable build time;
# the others, the interpreter's objects, gain nothing from it but a longer compile
OPTIMIZE_TYPED = [] if os.name == "nt" else ["-O3", "-g0"]


def _native_build():
    spec = importlib.util.spec_from_file_location("_pfc_native_build", HERE / "fmus" / "native_build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BuildExt(build_ext):
    """build_ext, then the FMI binary into the package's fmus/native folder."""

    def finalize_options(self):
        super().finalize_options()
        self.unprofiled = []        # the modules that did not compile with their profile (compiled without)
        self.base_args = {}         # module -> its flags before the profile's (a fallback compiles with them)
        if not self.parallel:
            self.parallel = os.cpu_count() or 1     # the modules compile independently

    def build_extension(self, ext):
        # each module is optional on its own: one that fails to compile runs as Python, the
        # others stay compiled
        try:
            try:
                super().build_extension(ext)
            except Exception as exc:  # noqa: BLE001 - a compiler error of any kind
                if "-fprofile-use" not in ext.extra_compile_args:
                    raise
                # with its profile it does not compile (e.g. the counts do not match the code):
                # without it, as a build without a profile does
                print(f"warning: {ext.name} did not compile with its profile ({type(exc).__name__}: "
                      f"{exc}); it is compiled without")
                ext.extra_compile_args = list(self.base_args.get(ext.name, OPTIMIZE))
                super().build_extension(ext)
                self.unprofiled.append(ext.name)
        except Exception as exc:  # noqa: BLE001 - a compiler error of any kind
            _disown(ext.name, [Path(self.get_ext_fullpath(ext.name))], [Path(self.build_lib)])
            print(f"warning: {ext.name} was not compiled ({type(exc).__name__}: {exc}); it runs as "
                  f"plain Python")

    def _compile(self) -> bool:
        """Build the extensions; False (each disowned, so that they run as plain Python) when
        the build as a whole fails."""
        try:
            super().run()
            return True
        except Exception as exc:  # noqa: BLE001 - e.g. no compiler at all (not a CompileError)
            # the modules run as plain Python without it (models/compiled.py)
            for ext in self.extensions:
                _disown(ext.name, [Path(self.get_ext_fullpath(ext.name))], [Path(self.build_lib)])
            print(f"warning: the compiled modules were not built ({type(exc).__name__}: {exc}); "
                  f"they run as plain Python")
            return False

    def _compile_profiled(self, guided) -> None:
        """Profile-guided optimisation of the extensions `guided` (the others are compiled
        once, as usual): compile them instrumented, fly the profile flights on them, compile
        them again with the counts; without counts (the flights failed), again without."""
        compiler, force = self.compiler, self.force     # what run() turns into a compiler object
        self.base_args = base = {ext.name: list(ext.extra_compile_args) for ext in guided}
        with tempfile.TemporaryDirectory(prefix="pfc-profile-") as counts:
            self.force = True               # an up-to-date binary is not instrumented
            for ext in guided:
                ext.extra_compile_args = base[ext.name] + ["-fprofile-generate", f"-fprofile-dir={counts}",
                                                           "-fprofile-update=single"]
                ext.extra_link_args = ["-fprofile-generate"]
            if not self._compile():
                return
            root = _importable_root(self, counts)
            started = time.perf_counter()
            failure = _fly_profile_flights(root, counts)
            flown = time.perf_counter() - started
            for ext in guided:
                ext.extra_compile_args = base[ext.name] + ([] if failure else [
                    "-fprofile-use", f"-fprofile-dir={counts}", "-fprofile-correction", "-Wno-missing-profile"])
                ext.extra_link_args = []
            # compile them again (their sources have not changed), and only them
            everything, self.extensions, self.compiler = self.extensions, guided, compiler
            try:
                if not self._compile():
                    return
            finally:
                self.extensions, self.force = everything, force
            if failure:
                print(f"warning: the compiled modules are not profile-guided: the profile flights failed "
                      f"({failure}); they are compiled without a profile")
            else:
                print(f"compiled {len(guided) - len(self.unprofiled)} modules with profile-guided optimisation "
                      f"(profile flights: {flown:.0f} s)"
                      + (f"; {len(self.unprofiled)} without it (above)" if self.unprofiled else ""))

    def run(self):
        guided = [] if NO_PROFILE else _profiled_extensions(self.extensions)
        if guided:
            self._compile_profiled(guided)
        else:
            self._compile()
        if PURE:
            return
        if self.inplace:
            dest = HERE / "fmus" / "native"
        else:
            dest = Path(self.build_lib) / "parafoil_cosim" / "fmus" / "native"
        nb = _native_build()
        for built, message in nb.compile_binaries(dest):      # the FMI 2.0 and 3.0 binaries
            # optional, like the compiled model core: the FMU build says what it falls back to
            print(("" if built else "warning: the FMUs' FMI binary was not built: ") + message)


class BinaryDistribution(Distribution):
    """A wheel with the compiled FMI binary is platform-specific even without extensions."""

    def has_ext_modules(self):
        return not PURE


def _disown(ext_name: str, binaries, build_libs=()) -> None:
    """No binary may claim a source it was not compiled from: a module that is not compiled
    loses its stamp (so that a binary of an earlier build is never taken for current, see
    models/compiled.py) and any binary an earlier build left."""
    package, _, name = ext_name.rpartition(".")
    folder = package.rsplit(".", 1)[-1]
    stamps = [HERE / folder / f"{name}.compiled-from"]
    stamps += [Path(lib) / "parafoil_cosim" / folder / f"{name}.compiled-from" for lib in build_libs]
    for path in list(binaries) + stamps:
        path.unlink(missing_ok=True)


def _compiler_is_gcc() -> bool:
    """Whether the C compiler the build uses (CC, else Python's own) is GCC: its profile flags
    are the ones this build passes."""
    cc = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc")
    try:
        banner = subprocess.run(cc[:1] + ["--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return False
    return "Free Software Foundation" in banner and "clang" not in banner.lower()


def _profiled_extensions(extensions) -> list:
    """The extensions compiled with a profile (models/compiled.py's PROFILED), where the
    compiler is GCC; none elsewhere."""
    if os.name == "nt" or not extensions:
        return []
    compiled, _ = _compiled_modules()
    guided = [e for e in extensions if e.name.split(".")[-1] in compiled.PROFILED]
    if guided and not _compiler_is_gcc():
        print("note: the compiler is not GCC: the compiled modules are compiled without a profile")
        return []
    return guided


def _importable_root(cmd, scratch: str) -> str:
    """A folder from which `parafoil_cosim` imports as just built: the build folder, or for an
    in-place build a link to this tree."""
    if not cmd.inplace:
        return str(Path(cmd.build_lib).resolve())
    root = Path(scratch) / "importable"
    root.mkdir()
    (root / "parafoil_cosim").symlink_to(HERE, target_is_directory=True)
    return str(root)


def _fly_profile_flights(root: str, counts: str) -> str:
    """Fly orchestration/profile_flights.py on the instrumented binaries, in as many processes
    as there are processors (at most two); '' when all of them succeeded, else what failed."""
    workers = max(1, min(2, os.cpu_count() or 1))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p]),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    command = [sys.executable, "-m", "parafoil_cosim.orchestration.profile_flights"]
    procs = [subprocess.Popen(command + [str(i), str(workers)], cwd=counts, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for i in range(workers)]
    failures = []
    for p in procs:
        try:
            _, err = p.communicate(timeout=1200)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
            failures.append("a process took longer than 1200 s")
            continue
        if p.returncode != 0:
            last = (err or "").strip().splitlines()[-1:] or [f"exit code {p.returncode}"]
            failures.append(last[0])
    return "; ".join(failures)


def _compiled_modules():
    """(package folder, module) of every compiled module, from models/compiled.py (one list)."""
    spec = importlib.util.spec_from_file_location("_pfc_compiled", HERE / "models" / "compiled.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, ([("models", m) for m in module.MODELS]
                    + [("orchestration", m) for m in module.ORCHESTRATION])


# A Cython module looks an import up in sys.modules by the name it would have in the package it
# was compiled for (parafoil_cosim.models.x) before it imports. In the copies of the package
# the FMUs bundle under names of their own, `from .errors import ...` would then take the
# host's module whenever the host has it loaded. That lookup is patched out of the generated C:
# imports are resolved by the import system relative to the module's own package, as in
# Python. A module whose generated code is not of the expected form is not compiled (it runs
# as Python). (The entry a module makes for itself under its compiled name is models.compiled's.)
_IMPORT_LOOKUP = "module_found = __Pyx__Import_Lookup(qualname, imported_names, len_imported_names, &module);"
_PATCHED = "/* parafoil-cosim: imports relative to the module's own package */"


def _patch_generated(c_file: Path) -> bool:
    text = c_file.read_text(encoding="utf-8")
    if _PATCHED in text or "static int __Pyx__Import_Lookup(" not in text:
        return True
    if text.count(_IMPORT_LOOKUP) != 1:
        return False
    text = text.replace(_IMPORT_LOOKUP, "module_found = 0; (void)__Pyx__Import_Lookup;")
    c_file.write_text(text + "\n" + _PATCHED + "\n", encoding="utf-8")    # Cython checks the first line
    return True


ext_modules = []
if not PURE:
    try:
        from Cython.Build import cythonize
    except ImportError:
        cythonize = None
    if cythonize is not None:
        compiled, modules = _compiled_modules()

        def stamped_extension(package_folder: str, module: str, source: str):
            """The module `module` of the package folder `package_folder`, compiled from `source`
            (a path from the repository root), and its stamp beside the binary: the binary is used
            only while the text it is loaded beside still has this content (models/compiled.py),
            so an edited source is never shadowed by a stale binary."""
            stamp = (HERE / package_folder / module).with_suffix(compiled.STAMP_SUFFIX)
            stamp.write_text(compiled.source_digest(HERE / source) + "\n", encoding="ascii")
            return Extension(f"{compiled.COMPILED_AS[package_folder]}.{module}", [source], optional=True,
                             extra_compile_args=list(OPTIMIZE_TYPED if module in compiled.TYPED else OPTIMIZE))

        extensions = [stamped_extension(folder, name, f"{folder}/{name}.py") for folder, name in modules]
        # the FMUs' adapter: compiled from its source in fmus/ as the models package's module
        # `fmu_common` (its name inside the FMUs), stamped with that source beside the binary
        folder, name = compiled.ADAPTER_SOURCE
        extensions.append(stamped_extension("models", compiled.ADAPTER, f"{folder}/{name}.py"))
        extensions += [stamped_extension("orchestration", name, f"orchestration/{name}.pyx")
                       for name in compiled.ORCHESTRATION_PYX]
        # eq4 and input_ranges are written for the compiler (their annotations are C types);
        # every other module is compiled as the Python it is: its annotations stay
        # documentation, so that values are checked by the code's own messages and never
        # converted or refused by the compiler
        typed = [e for e in extensions
                 if e.name.split(".")[-1] in compiled.TYPED or e.sources[0].endswith(".pyx")]
        plain = [e for e in extensions if e not in typed]
        generated = (cythonize(typed, build_dir="build/cython", quiet=True,
                               compiler_directives={"language_level": 3})
                     + cythonize(plain, build_dir="build/cython", quiet=True,
                                 compiler_directives={"language_level": 3, "annotation_typing": False}))
        for ext in generated:
            if all(_patch_generated(HERE / c) for c in ext.sources if c.endswith(".c")):
                ext_modules.append(ext)
            else:
                folder, name = ext.name.split(".")[-2:]
                builds = list((HERE / "build").glob("lib*"))
                _disown(ext.name, [d / f"{name}{suffix}" for d in [HERE / folder]
                                   + [b / "parafoil_cosim" / folder for b in builds]
                                   for suffix in importlib.machinery.EXTENSION_SUFFIXES], builds)
                print(f"warning: {ext.name} is not compiled (its generated C is not of the form this "
                      f"build patches); it runs as plain Python")

setup(ext_modules=ext_modules, cmdclass={"build_ext": BuildExt}, distclass=BinaryDistribution)
