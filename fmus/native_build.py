"""Compile the FMUs' own FMI binaries (fmus/native/fmi2_python.c, and fmi3_python.c for FMI 3.0)
with the C compiler.

`setup.py` calls `compile_binary` at install time (like the Cython model core); the FMU build
(`fmus/build.py`) copies the result into every FMU as ``binaries/linux64/<model>.so``. Where
no C compiler works the install still succeeds, and the FMU build falls back to pythonfmu's
prebuilt binary and says so (C/C++ hosts then need `parafoil-cosim fmu-env`).

Standard library only: setup.py loads this file by path before the package is installed.
``python -m parafoil_cosim.fmus.native_build`` recompiles in place (a development checkout).
"""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Optional

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "native" / "fmi2_python.c"
BINARY_NAME = "fmi2_python.so"
# the FMI 3.0 binary: its entry points over the FMI 2.0 binary's core, which it includes
SOURCE3 = HERE / "native" / "fmi3_python.c"
BINARY3_NAME = "fmi3_python.so"
STAMP_SUFFIX = ".compiled-from"
CFLAGS = ["-std=gnu11", "-O2", "-g0", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra",
          "-Wno-format-truncation"]
# nodelete: a host that dlcloses the library must not unmap code the interpreter may still run
LDFLAGS = ["-shared", "-Wl,-z,nodelete", "-Wl,--no-undefined"]
LIBS = ["-ldl", "-lpthread"]


def platform_folder() -> Optional[str]:
    """The FMI binaries folder this machine's binary goes to, or None where the binary has no port."""
    if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
        return "linux64"
    return None


def source_digest(source: Path = SOURCE) -> str:
    if source == SOURCE3:               # it includes the FMI 2.0 binary's source
        return hashlib.sha256(SOURCE3.read_bytes() + b"\0" + SOURCE.read_bytes()).hexdigest()
    return hashlib.sha256(source.read_bytes()).hexdigest()


def binary_for(fmi_version: int) -> tuple[Path, str]:
    """(source, binary file name) of the binary of an FMI version (2 or 3)."""
    return (SOURCE3, BINARY3_NAME) if fmi_version == 3 else (SOURCE, BINARY_NAME)


def compiler_command() -> Optional[list[str]]:
    """The C compiler: $CC (may carry flags), else cc or gcc on PATH; None if there is none."""
    cc = os.environ.get("CC", "").strip()
    if cc:
        parts = shlex.split(cc)
        return parts if shutil.which(parts[0]) else None
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def compile_binaries(out_dir) -> list[tuple[Optional[Path], str]]:
    """Both binaries (FMI 2.0 and 3.0) into out_dir: [(path or None, message), ...]."""
    return [compile_binary(out_dir), compile_binary(out_dir, SOURCE3, BINARY3_NAME)]


def compile_binary(out_dir, source: Path = SOURCE, name: str = BINARY_NAME) -> tuple[Optional[Path], str]:
    """Compile `source` into out_dir/`name` (default fmi2_python.so; with a stamp of the
    source's SHA-256).

    Returns (path, message) on success, (None, reason) when it cannot be built here: no
    port for this platform, no compiler, or the compiler failed (its first error lines).
    """
    if platform_folder() is None:
        return None, f"no FMU binary port for {sys.platform} {platform.machine()} (Linux x86_64 only)"
    cc = compiler_command()
    if cc is None:
        return None, "no C compiler found (set CC, or install gcc)"
    out_dir = Path(out_dir)
    dest = out_dir / name
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        return _compile(cc, source, out_dir, dest)
    except OSError as exc:
        return None, f"cannot write the binary into {out_dir}: {exc}"


def _compile(cc, source, out_dir, dest):
    with tempfile.TemporaryDirectory(prefix="pfc_cc_") as tmp:
        tmp_out = Path(tmp) / dest.name
        cmd = [*cc, *CFLAGS, "-o", str(tmp_out), str(source), *LDFLAGS, *LIBS]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return None, f"the C compiler {cc[0]} could not run: {exc}"
        if r.returncode != 0 or not tmp_out.is_file():
            first = "\n".join((r.stderr or r.stdout).strip().splitlines()[:8])
            return None, f"the C compiler {cc[0]} failed (exit {r.returncode}):\n{first}"
        shutil.copyfile(tmp_out, dest)
        dest.chmod(0o755)
    (out_dir / (dest.name + STAMP_SUFFIX)).write_text(source_digest(source) + "\n", encoding="ascii")
    return dest, f"compiled {source.name} with {cc[0]} into {dest}"


def installed_binary(folder: Path = HERE / "native", fmi_version: int = 2) -> tuple[Optional[Path], str]:
    """The compiled binary (of `fmi_version`) beside this module, if it was compiled from the
    current source.

    Returns (path, note). A binary older than its source (a development checkout edited after
    install) is recompiled in place when a compiler is available.
    """
    source, name = binary_for(fmi_version)
    path = folder / name
    stamp = folder / (name + STAMP_SUFFIX)
    if not source.is_file():
        return (path, "no source to compare with") if path.is_file() else (None, "not installed")
    current = source_digest(source)
    if path.is_file() and stamp.is_file() and stamp.read_text(encoding="ascii").strip() == current:
        return path, "installed"
    if path.is_file() or os.environ.get("PARAFOIL_COSIM_PURE_PYTHON", "") not in ("1", "true", "yes"):
        built, msg = compile_binary(folder, source, name)
        if built is not None:
            return built, "recompiled (the installed binary was older than its source)" \
                if path.is_file() else "compiled"
        if path.is_file():
            return path, f"stale (compiled from an older source; {msg})"
        return None, msg
    return None, "not compiled (PARAFOIL_COSIM_PURE_PYTHON)"


def main(argv=None) -> int:
    ok = True
    for built, msg in compile_binaries(HERE / "native"):
        print(msg, file=sys.stdout if built else sys.stderr)
        ok = ok and built is not None
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
