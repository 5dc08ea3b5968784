"""Build the project's FMUs with pythonfmu, each self-contained and uniquely named.

For every FMU the build stages, in a temporary folder:

* the model package (`models/`, Python files, data and the compiled modules) copied as the
  package ``pfc_models_<code tag>``, with the adapter base `fmus/common.py` inside it as
  ``pfc_models_<code tag>.fmu_common``;
* the slave template (e.g. `fmus/parafoil9dof.py`) as the module ``<prefix>_<tag>_slave``,
  its ``_BUILD = {...}`` line rewritten to name that package;
* resources: the vehicle (``vehicle.json``, for the parafoil plant and the controller's
  onboard model, ``parawing.json`` for the parawing plant: what an empty vehicle file
  parameter means), ``build_info.json``, and what the
  FMU's binary needs to find and start a Python in a host that has none:
  ``pfc-fmi2-bridge.py`` (fmus/fmi_bridge.py), ``python-probe.py`` (fmus/python_probe.py),
  ``python-requires.txt`` (the modules beyond the standard library the FMU imports),
  ``python-built-with.txt`` (the probe's description of the building interpreter) and
  ``python.txt`` (where a user may name another interpreter).

``tag`` is the first 8 hex digits of a SHA-256 over everything bundled (sources, data,
vehicle, FMU name, pythonfmu version), ``code tag`` the same over the package alone (its
files, the adapter's text, the pythonfmu version): two FMUs share a name only when they
bundle identical content, so FMUs built from different sources never collide in one
interpreter, and an FMU never picks up the host's `parafoil_cosim`. The FMUs of one build
(or of any builds of the same code) do share their package: in one process it is loaded
once, by the first of them, and the others use it (each adds its own copy of the package's
folder to the package's search path, `common.import_package`). One copy of the compiled
modules then serves the whole system: a copy per FMU would cost time a step, as the
processor's caches and branch predictors hold each copy apart (README, Performance).
pythonfmu then zips it all under
``resources/`` and adds its binaries; the Linux x86_64 one is replaced by the project's own
(fmus/native/fmi2_python.c, compiled at install: it starts a Python itself in hosts that
have none and keeps one thread state per host thread), or kept, with a warning, where
that binary could not be compiled. The result is checked with fmpy's validator.

``fmi_version=3`` (``build --fmi-version 3``) builds the FMI 3.0 co-simulation FMU of the same
slave and models: the adapter base is bundled with ``FMI_VERSION = 3`` (so the tag, the package
name and the instantiation token differ from the FMI 2.0 build's), the model description is FMI
3.0's, and the archive carries the project's FMI 3.0 binary (fmus/native/fmi3_python.c) as
``binaries/x86_64-linux/<model>.so`` instead of pythonfmu's FMI 2.0 binaries and sources.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
import shutil
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional

HERE = Path(__file__).resolve().parent
MODELS_DIR = HERE.parent / "models"
COMMON_FILE = HERE / "common.py"
_BUILD_LINE = re.compile(r"^_BUILD = \{.*\}$", re.MULTILINE)
_COPY_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.pyo", ".*")


@dataclass(frozen=True)
class FmuSpec:
    """How to build one FMU: its model identifier, slave template and bundled names."""

    name: str                 # model identifier = slave class name = FMU file stem
    template: str             # slave template, a file in fmus/
    prefix: str               # the slave module's name prefix (lower case, unique per FMU)
    needs_vehicle: bool = False
    requires: tuple[str, ...] = ()   # modules beyond the standard library imported at run time
    vehicle_kind: str = "parafoil"   # what needs_vehicle bundles: "parafoil" (vehicle.json) or "parawing"


FMU_SPECS: dict[str, FmuSpec] = {
    "Parafoil9DOF": FmuSpec("Parafoil9DOF", "parafoil9dof.py", "pfc_parafoil9dof", needs_vehicle=True),
    # the Dryden turbulence draws from numpy's seeded PCG64 (and saves its state)
    "WindAtmosphere": FmuSpec("WindAtmosphere", "wind_atmosphere.py", "pfc_windatmosphere", requires=("numpy",)),
    "NDIController": FmuSpec("NDIController", "ndi_controller.py", "pfc_ndicontroller", needs_vehicle=True),
    "Parawing6DOF": FmuSpec("Parawing6DOF", "parawing6dof.py", "pfc_parawing6dof", needs_vehicle=True,
                            vehicle_kind="parawing"),
    # the sensors' noise streams are numpy's seeded PCG64 (their state saved)
    "Sensors": FmuSpec("Sensors", "sensors.py", "pfc_sensors", requires=("numpy",)),
}

PYTHON_TXT = """\
# The Python this FMU starts when its host runs none (C/C++ co-simulation tools): write the
# path of a python3 executable (CPython >= 3.10 with a shared libpython and the modules listed
# in python-requires.txt) on the first line that is not a comment.
# Order of precedence: a Python already running in the host process; the environment variable
# PARAFOIL_COSIM_FMU_PYTHON; this file; the Python the FMU was built with
# (python-built-with.txt); python3 on PATH.
"""


class BuildError(RuntimeError):
    """The FMU could not be built or does not validate."""


FMI_VERSIONS = (2, 3)
# where each version's binary for Linux x86_64 goes in an FMU (FMI 3.0 names platforms by
# architecture and operating system)
BINARY_FOLDER = {2: "linux64", 3: "x86_64-linux"}
_FMI_VERSION_LINE = re.compile(r"^FMI_VERSION = 2$", re.MULTILINE)


def fmi_binary(fmi_version: int = 2) -> tuple[Optional[Path], str]:
    """The project's FMI binary (of `fmi_version`) for this platform (compiled at install), or
    (None, why not)."""
    from . import native_build

    if native_build.platform_folder() is None:
        return None, f"no port of the project's binary to {sys.platform}"
    return native_build.installed_binary(fmi_version=fmi_version)


def check_fmi_version(fmi_version) -> int:
    """2 or 3 (also given as '2', '2.0', '3', '3.0'); BuildError otherwise."""
    text = str(fmi_version).strip()
    for v in FMI_VERSIONS:
        if text in (str(v), f"{v}.0"):
            return v
    raise BuildError(f"FMI version {fmi_version!r}: expected 2 (FMI 2.0) or 3 (FMI 3.0)")


def _checked_document_json(path: Path, load, what: str) -> bytes:
    """A vehicle document (TOML or JSON) as JSON bytes after `load` (the model's own loader)
    accepted it; BuildError naming the file and the field otherwise."""
    import json

    from ..models.errors import ModelInputError, VehicleFileError
    from ..models.vehicle import read_vehicle_document

    if path.suffix.lower() not in (".toml", ".json"):
        raise BuildError(f"{what} {str(path)!r}: expected a TOML (.toml) or JSON (.json) file")
    try:
        load(path)                  # raises VehicleFileError naming the field
        return json.dumps(read_vehicle_document(path), indent=1).encode()
    except (VehicleFileError, ModelInputError, OSError) as exc:
        raise BuildError(f"{what} {str(path)!r}: {exc}") from None


def vehicle_json(vehicle_file=None) -> bytes:
    """A vehicle file (TOML) as JSON bytes, checked with the model's own loader.

    Built into the plant and controller FMUs as resources/vehicle.json: the vehicle an
    empty vehicle_file / onboard_vehicle_file parameter means. JSON, so that an FMU host
    needs no TOML reader (Python 3.10 has none in its standard library).
    """
    from ..models.vehicle import DEFAULT_VEHICLE_FILE, load_vehicle

    path = Path(vehicle_file) if vehicle_file is not None else DEFAULT_VEHICLE_FILE
    return _checked_document_json(path, load_vehicle, "vehicle file")


def parawing_json(parawing_file=None) -> bytes:
    """A parawing vehicle file (TOML or JSON) as JSON bytes, checked with the model's own loader.

    Built into the parawing FMU as resources/parawing.json: the vehicle an empty vehicle_file
    parameter means (default: the 40.2 m keel parawing, models/data/parawing40.toml).
    """
    from ..models.parawing import PARAWING40_FILE, load_parawing

    path = Path(parawing_file) if parawing_file is not None else PARAWING40_FILE
    return _checked_document_json(path, load_parawing, "parawing file")


def _package_files(root: Path) -> list[tuple[str, bytes]]:
    out = []
    for f in sorted(root.rglob("*")):
        rel = f.relative_to(root)
        if f.is_file() and not any(p == "__pycache__" or p.startswith(".") for p in rel.parts) \
                and f.suffix not in (".pyc", ".pyo"):
            out.append((rel.as_posix(), f.read_bytes()))
    return out


def _keep_adapter_binary(adapter: Path) -> None:
    """Keep the compiled adapter (models/fmu_common.<ext>, from fmus/common.py) beside the
    adapter's text in a staged package only where it was compiled from this very text: the
    FMI 2.0 text of an unedited install. Elsewhere (the FMI 3.0 text, an edited source) the
    binary and its stamp are dropped and the FMU runs the text as Python, without the import
    guard's warning in every process that loads it."""
    from ..models import compiled

    binary = compiled.binary_of(adapter)
    if binary is not None and compiled.is_current(adapter):
        return
    for path in ([binary] if binary is not None else []) + [adapter.with_suffix(compiled.STAMP_SUFFIX)]:
        path.unlink(missing_ok=True)


def project_version() -> str:
    """Version of the installed parafoil-cosim distribution (written into the FMUs)."""
    from importlib import metadata

    try:
        return metadata.version("parafoil-cosim")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "0+unknown"


def bundle_tag(spec: FmuSpec, files: Iterable[tuple[str, bytes]]) -> str:
    """8 hex digits identifying the bundled content."""
    import pythonfmu

    return _digest(f"{spec.name}\0{spec.prefix}\0pythonfmu {pythonfmu.__version__}\0", files)


PACKAGE_PREFIX = "pfc_models"     # the bundled model package's name: PACKAGE_PREFIX_<code tag>


def package_tag(files: Iterable[tuple[str, bytes]]) -> str:
    """8 hex digits identifying the bundled model package's content (shared by every FMU
    that bundles the same)."""
    import pythonfmu

    return _digest(f"{PACKAGE_PREFIX}\0pythonfmu {pythonfmu.__version__}\0", files)


def _digest(header: str, files: Iterable[tuple[str, bytes]]) -> str:
    h = hashlib.sha256()
    h.update(header.encode())
    for name, data in files:
        h.update(name.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
    return h.hexdigest()[:8]


@contextlib.contextmanager
def _isolated_import_state(*prefixes: str):
    """Undo what pythonfmu's builder leaves behind: sys.path entries and bundled modules."""
    path = list(sys.path)
    modules = set(sys.modules)
    dont_write = sys.dont_write_bytecode
    sys.dont_write_bytecode = True
    try:
        yield
    finally:
        sys.dont_write_bytecode = dont_write
        sys.path[:] = path
        for name in set(sys.modules) - modules:
            if name.startswith(prefixes):
                del sys.modules[name]


def build_fmu(name: str, out_dir, *, vehicle_file=None, models_dir=None, validate: bool = True,
              binary: str = "auto", parawing_file=None, fmi_version: int = 2) -> Path:
    """Build one FMU into out_dir/<name>.fmu and return its path.

    ``vehicle_file``: the built-in vehicle of the parafoil plant and the controller (TOML or
    JSON; default: the project's 135 kg vehicle). ``parawing_file``: the built-in vehicle of
    the parawing plant (default: the 40.2 m keel parawing). ``models_dir``: the model package
    to bundle (default: the one this module belongs to; tests use a modified copy).
    ``binary``: "auto" (the project's binary where it was compiled, else pythonfmu's with a
    warning), "project" (an error if it is missing) or "pythonfmu".
    ``fmi_version``: 2 (FMI 2.0) or 3 (FMI 3.0: the same slave and model code, the adapter base
    bundled with FMI_VERSION = 3, the project's FMI 3.0 binary, which is required: pythonfmu3's
    cannot load these slaves).
    """
    from pythonfmu.builder import FmuBuilder

    fmi_version = check_fmi_version(fmi_version)
    if name not in FMU_SPECS:
        raise BuildError(f"unknown FMU {name!r}; available: {', '.join(FMU_SPECS)}")
    spec = FMU_SPECS[name]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    models_dir = Path(models_dir) if models_dir is not None else MODELS_DIR
    if not (models_dir / "__init__.py").is_file():
        raise BuildError(f"{models_dir} is not the model package (no __init__.py)")

    template = (HERE / spec.template).read_text(encoding="utf-8")
    if len(_BUILD_LINE.findall(template)) != 1:
        raise BuildError(f"{spec.template} must contain exactly one line '_BUILD = {{...}}'")
    common = COMMON_FILE.read_text(encoding="utf-8")
    if re.search(r"^\s*from \.|^\s*import parafoil_cosim|^\s*from parafoil_cosim", common, re.MULTILINE):
        raise BuildError("fmus/common.py must import only the standard library and pythonfmu")

    if binary not in ("auto", "project", "pythonfmu"):
        raise BuildError(f"binary {binary!r}: expected 'auto', 'project' or 'pythonfmu'")
    if fmi_version == 3:
        if binary == "pythonfmu":
            raise BuildError("an FMI 3.0 FMU carries the project's FMI 3.0 binary; pythonfmu's binaries "
                             "are FMI 2.0 (and pythonfmu3's finds no slave class derived as these are)")
        common = _FMI_VERSION_LINE.sub("FMI_VERSION = 3", common, count=1)
        if "\nFMI_VERSION = 3\n" not in common:
            raise BuildError("fmus/common.py must contain exactly one line 'FMI_VERSION = 2'")
    own_binary, binary_note = (None, "pythonfmu's binary requested") if binary == "pythonfmu" \
        else fmi_binary(fmi_version)
    if own_binary is None and (binary == "project" or fmi_version == 3):
        raise BuildError(f"the project's FMI {fmi_version}.0 binary is not available: {binary_note}")

    resources: dict[str, bytes] = {}
    vehicle_name = None
    if spec.needs_vehicle and spec.vehicle_kind == "parawing":
        resources["parawing.json"] = parawing_json(parawing_file)
        vehicle_name = str(parawing_file) if parawing_file is not None else "default"
    elif spec.needs_vehicle:
        resources["vehicle.json"] = vehicle_json(vehicle_file)
        vehicle_name = str(vehicle_file) if vehicle_file is not None else "default"

    code = [("models/" + n, d) for n, d in _package_files(models_dir)]
    code.append(("fmu_common.py", common.encode()))
    files = code + [("template.py", template.encode())]
    files += sorted(resources.items())
    version = project_version()
    files.append(("version", version.encode()))
    tag = bundle_tag(spec, files)
    package = f"{PACKAGE_PREFIX}_{package_tag(code)}"
    slave_module = f"{spec.prefix}_{tag}_slave"
    build = {"package": package, "common": f"{package}.fmu_common", "tag": tag, "version": version}
    slave_source = _BUILD_LINE.sub(lambda m: f"_BUILD = {build!r}", template, count=1)

    from . import fmi_bridge, python_probe

    resources["pfc-fmi2-bridge.py"] = Path(fmi_bridge.__file__).read_bytes()
    resources["python-probe.py"] = Path(python_probe.__file__).read_bytes()
    resources["python-requires.txt"] = "".join(m + "\n" for m in spec.requires).encode()
    resources["python.txt"] = PYTHON_TXT.encode()
    # not part of the tag: it describes the building machine, not the bundled code
    resources["python-built-with.txt"] = ("\n".join(python_probe.describe(spec.requires)) + "\n").encode()

    import pythonfmu
    info = {"model_identifier": name, "version": version, "package": package,
            "slave_module": slave_module, "tag": tag,
            "vehicle": vehicle_name, "pythonfmu": pythonfmu.__version__,
            "python_built_with": sys.version.split()[0],
            "fmi_version": f"{fmi_version}.0",
            f"fmi_binary_{BINARY_FOLDER[fmi_version]}": f"parafoil-cosim fmi{fmi_version}_python"
            if own_binary is not None else "pythonfmu",
            "built": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    resources["build_info.json"] = json.dumps(info, indent=1).encode("utf-8")

    dest = out_dir / f"{name}.fmu"
    with tempfile.TemporaryDirectory(prefix="pfc_build_") as tmp:
        stage = Path(tmp)
        shutil.copytree(models_dir, stage / package, ignore=_COPY_IGNORE)
        (stage / package / "fmu_common.py").write_text(common, encoding="utf-8")
        _keep_adapter_binary(stage / package / "fmu_common.py")
        script = stage / f"{slave_module}.py"
        script.write_text(slave_source, encoding="utf-8")
        project = [stage / package]
        for fname, data in resources.items():
            (stage / fname).write_bytes(data)
            project.append(stage / fname)
        with _isolated_import_state(spec.prefix, package):
            try:
                built = FmuBuilder.build_FMU(script, dest=dest, project_files=project)
            except Exception as exc:
                raise BuildError(f"pythonfmu could not build {name}: {type(exc).__name__}: {exc}") from exc
    built = Path(built)
    if fmi_version == 3:
        # pythonfmu zipped its FMI 2.0 binaries and their sources: none of them serves FMI 3.0
        _replace_binary(built, f"binaries/{BINARY_FOLDER[3]}/{name}.so", own_binary,
                        drop=lambda m: m.startswith(("binaries/", "sources/")))
    elif own_binary is not None:
        _replace_binary(built, f"binaries/linux64/{name}.so", own_binary)
    else:
        import warnings
        warnings.warn(f"{name}.fmu carries pythonfmu's Linux binary ({binary_note}): C/C++ hosts "
                      f"then need the environment of `parafoil-cosim fmu-env`", stacklevel=2)
    _check_archive(built, spec, slave_module, fmi_version)
    if validate:
        from fmpy.validation import validate_fmu

        problems = validate_fmu(str(built))
        if problems:
            raise BuildError(f"{built} does not validate:\n  " + "\n  ".join(problems))
    return built


def _replace_binary(fmu: Path, member: str, binary: Path, drop=None) -> None:
    """Rewrite the archive with `member` replaced by the file `binary` (and without the members
    for which `drop` is true)."""
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename != member and not (drop is not None and drop(item.filename)):
                dst.writestr(item, src.read(item.filename))
        info = zipfile.ZipInfo(member, date_time=time.gmtime(binary.stat().st_mtime)[:6])
        info.external_attr = 0o755 << 16
        info.compress_type = zipfile.ZIP_DEFLATED
        dst.writestr(info, binary.read_bytes())
    tmp.replace(fmu)


def _check_archive(path: Path, spec: FmuSpec, slave_module: str, fmi_version: int = 2) -> None:
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        slave = zf.read("resources/slavemodule.txt").decode().strip()
        md = zf.read("modelDescription.xml").decode()
    if slave != slave_module:
        raise BuildError(f"{path}: slavemodule.txt names {slave!r}, expected {slave_module!r}")
    if f'modelIdentifier="{spec.name}"' not in md:
        raise BuildError(f"{path}: modelIdentifier is not {spec.name!r}")
    if f'fmiVersion="{fmi_version}.0"' not in md:
        raise BuildError(f"{path}: modelDescription.xml is not FMI {fmi_version}.0")
    member = f"binaries/{BINARY_FOLDER[fmi_version]}/{spec.name}.so"
    if member not in names:
        raise BuildError(f"{path}: no Linux binary {member}")


def build_fmus(out_dir, names=None, *, vehicle_file=None, parawing_file=None, fmi_version: int = 2) -> list[Path]:
    """Build the named FMUs (default: all) of an FMI version (2 or 3) into out_dir; returns
    their paths."""
    names = list(FMU_SPECS) if names is None else list(names)
    unknown = [n for n in names if n not in FMU_SPECS]
    if unknown:
        raise BuildError(f"unknown FMU(s) {unknown}; available: {', '.join(FMU_SPECS)}")
    return [build_fmu(n, out_dir, vehicle_file=vehicle_file, parawing_file=parawing_file,
                      fmi_version=fmi_version) for n in names]


# ----- command line ------------------------------------------------------------------------

def _cmd_build(args) -> int:
    t0 = time.perf_counter()
    try:
        paths = build_fmus(args.out, args.fmu or None, vehicle_file=args.vehicle,
                           parawing_file=getattr(args, "parawing", None), fmi_version=args.fmi_version)
    except BuildError as exc:
        print(f"parafoil-cosim build: error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"{p}  ({p.stat().st_size / 1024:.0f} kB)")
    print(f"built {len(paths)} FMU(s) in {time.perf_counter() - t0:.1f} s")
    return 0


def add_build_subcommand(subparsers) -> None:
    """Add `build --out DIR [--fmu NAME ...] [--vehicle FILE]` to an argparse subparsers object."""
    p = subparsers.add_parser("build", help="build the FMUs",
                              description="Build the co-simulation FMUs (self-contained Python FMUs: "
                                          "the host needs a CPython >= 3.10 with a shared libpython; the "
                                          "wind FMU also numpy).")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--fmu", action="append", choices=sorted(FMU_SPECS), metavar="NAME",
                   help=f"FMU to build (repeatable; default all: {', '.join(FMU_SPECS)})")
    p.add_argument("--vehicle", default=None, metavar="FILE",
                   help="vehicle file (TOML) built into the plant FMU and the controller's onboard "
                        "model; default: the 135 kg vehicle")
    p.add_argument("--parawing", default=None, metavar="FILE",
                   help="parawing vehicle file (TOML) built into the parawing plant FMU; default: the 40.2 m "
                        "keel parawing")
    p.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, default=2, metavar="{2,3}",
                   help="FMI version of the FMUs: 2 (FMI 2.0, default) or 3 (FMI 3.0 co-simulation: the "
                        "same models; Float64 with units, Int32, Boolean flags, Enumerations)")
    p.set_defaults(func=_cmd_build)
