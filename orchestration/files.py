"""The files of the orchestration layer: documents (systems, scenarios, campaigns, records),
output folders, the per-version FMU cache and content hashes.

Every failure to read or write names the file and the reason in the error type the caller
gives (a one-line error of the command line), never a traceback.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path

try:  # Python >= 3.11
    import tomllib as _toml
except ImportError:  # pragma: no cover - Python 3.10 (tomli is a dependency there)
    import tomli as _toml

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
MODELS = ("Parafoil9DOF", "WindAtmosphere", "NDIController")


def builtin_names(folder: Path) -> list[str]:
    return sorted(p.stem for p in folder.glob("*.toml"))


def is_file(p) -> bool:
    """Whether `p` is a file (False for names the file system cannot hold)."""
    try:
        p = Path(p)
        return p.is_file()
    except (OSError, ValueError):      # a name too long for the file system, a NUL byte
        return False


def resolve(ref, folder: Path, what: str, error: type[Exception], base_dir: Path | None = None) -> Path:
    """A file path as given (relative to base_dir first, then to the working directory), or the
    built-in `folder/<ref>.toml`; else `error` listing the built-in ones."""
    if not isinstance(ref, (str, Path)) or not str(ref):
        raise error(f"{what} = {ref!r}: expected a built-in {what} name or a file")
    p = Path(ref)
    candidates = ([base_dir / p] if base_dir is not None and not p.is_absolute() else []) + [p]
    if isinstance(ref, str) and "/" not in ref and "\\" not in ref:
        candidates.append(folder / f"{ref}.toml")
    for c in candidates:
        if is_file(c):
            return c
    shown = str(ref) if len(str(ref)) <= 80 else str(ref)[:60] + f"... ({len(str(ref))} characters)"
    raise error(f"{what} {shown!r} is neither a file nor a built-in {what}; built-in: "
                f"{', '.join(builtin_names(folder)) or 'none'}")


def read_document(path: Path, what: str, error: type[Exception]) -> dict:
    """The table of a TOML file (a JSON file for .json: records); `error` naming the file and
    the reason when it cannot be read or parsed."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} file {str(path)!r} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise error(f"{what} file {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise error(f"{what} file {str(path)!r} is not valid JSON: {exc}") from None
    else:
        try:
            doc = _toml.loads(text)
        except _toml.TOMLDecodeError as exc:
            raise error(f"{what} file {str(path)!r} is not valid TOML: {exc}") from None
    if not isinstance(doc, dict):
        raise error(f"{what} file {str(path)!r} must hold a table (an object) of keys")
    return doc


def read_toml(path: Path, what: str, error: type[Exception]) -> tuple[dict, str]:
    """(table, text) of a TOML file (the campaign keeps its file's text)."""
    doc = read_document(path, what, error)
    return doc, Path(path).read_text(encoding="utf-8")


# ----- output folders --------------------------------------------------------------------------

def writable_folder(path, what: str, error: type[Exception]) -> Path:
    """Create the folder `path` (and its parents) and check a file can be written in it, before
    anything is computed; `error` naming the folder and the reason."""
    p = Path(path)
    if os.path.exists(p) and not os.path.isdir(p):
        raise error(f"{what} {str(p)!r} is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise error(f"{what} {str(p)!r} cannot be used: {exc.strerror or exc}"
                    + (f" ({exc.filename})" if exc.filename and str(exc.filename) != str(p) else "")) from None
    except ValueError as exc:               # a NUL byte in the name
        raise error(f"{what} {str(p)!r} cannot be used: {exc}") from None
    return p


def writable_file(path, what: str, error: type[Exception]) -> Path:
    """A file that can be written: its folder created and checked, the file not a folder."""
    p = Path(path)
    if p.name in ("", ".", ".."):
        raise error(f"{what} {str(p)!r} is not a file name")
    writable_folder(p.parent, f"the folder of {what}", error)
    if p.is_dir():
        raise error(f"{what} {str(p)!r} is a folder, not a file")
    return p


# ----- content hashes ------------------------------------------------------------------------------

_HASHES: dict[tuple, str] = {}         # (path, size, mtime) -> SHA-256, per process


def sha256_file(path) -> str:
    """SHA-256 (hex) of a file's content (remembered per process while its size and time stay)."""
    p = Path(path)
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    digest = _HASHES.get(key)
    if digest is None:
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        digest = _HASHES[key] = h.hexdigest()
    return digest


def source_hash(subdirs=("models", "fmus")) -> str:
    """SHA-256 (hex) over the package's sources and data in `subdirs` (names and contents): what
    an FMU bundles, or what the direct backend runs."""
    h = hashlib.sha256()
    for sub in subdirs:
        for p in sorted((PACKAGE_ROOT / sub).rglob("*")):
            if p.is_file() and p.suffix not in (".pyc", ".pyo") and "__pycache__" not in p.parts \
                    and not p.name.startswith("."):
                h.update(p.relative_to(PACKAGE_ROOT).as_posix().encode() + b"\0")
                h.update(bytes.fromhex(sha256_file(p)))
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def package_version() -> str:
    """The installed distribution's version (read once per process)."""
    from importlib import metadata
    try:
        return metadata.version("parafoil-cosim")
    except metadata.PackageNotFoundError:  # pragma: no cover - a bare checkout
        return "0+unknown"


# ----- the FMU cache ---------------------------------------------------------------------------------

def default_fmu_dir(fmi_version: int = 2) -> Path:
    """The per-version FMU cache (PARAFOIL_COSIM_FMU_DIR overrides it): a changed model means
    new FMUs. The FMI 3.0 FMUs have their own folder (fmus3-..., or fmi3/ inside the one
    PARAFOIL_COSIM_FMU_DIR names): the two builds have the same file names."""
    base = os.environ.get("PARAFOIL_COSIM_FMU_DIR")
    if base:
        return Path(base) / "fmi3" if fmi_version == 3 else Path(base)
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "parafoil-cosim" / f"fmus{'3' if fmi_version == 3 else ''}-{source_hash()[:12]}"


def fmu_folder(directory=None, fmi_version: int = 2) -> Path:
    return Path(directory) if directory is not None else default_fmu_dir(fmi_version)


def ensure_fmus(directory=None, models=MODELS, fmi_version: int = 2) -> dict[str, Path]:
    """The FMUs (of `fmi_version`, 2 or 3) in `directory` (default: that version's cache), built
    if missing.

    A folder that is a file or cannot be written raises ModelInputError naming it."""
    from ..models.errors import ModelInputError

    d = fmu_folder(directory, fmi_version)
    paths = {m: d / f"{m}.fmu" for m in models}
    missing = [m for m, p in paths.items() if not is_file(p)]
    if missing:
        for m in missing:
            if os.path.exists(paths[m]):
                raise ModelInputError(f"--fmus {str(d)!r}: {paths[m].name} there is not a file")
        writable_folder(d, "--fmus folder" if directory is not None else "FMU cache folder", ModelInputError)
        from ..fmus.build import build_fmus
        build_fmus(d, names=missing, fmi_version=fmi_version)
    return paths
