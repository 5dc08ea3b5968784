"""The FMUs' FMI binary is compiled at install time; without a compiler everything still works.

Where no C compiler is found the package installs, and the FMU build falls back to
pythonfmu's prebuilt binary with a warning (C/C++ hosts then need `parafoil-cosim fmu-env`).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from parafoil_cosim.fmus import native_build

ROOT = Path(__file__).resolve().parents[1]


def test_without_a_compiler_compiling_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    path, why = native_build.compile_binary(tmp_path / "out")
    assert path is None and "no C compiler" in why
    assert not (tmp_path / "out" / native_build.BINARY_NAME).exists()


def test_a_failing_compiler_is_reported_with_its_message(tmp_path, monkeypatch):
    broken = tmp_path / "broken.c"
    broken.write_text("int main( {\n")
    path, why = native_build.compile_binary(tmp_path / "out", source=broken)
    if native_build.compiler_command() is None:
        pytest.skip("no C compiler here")
    assert path is None and "failed" in why and "broken.c" in why


def test_the_installed_binary_is_current(tmp_path):
    """The binary beside the package is the one compiled from the source it carries."""
    path, note = native_build.installed_binary()
    if native_build.compiler_command() is None and path is None:
        pytest.skip("no C compiler here")
    assert path is not None, note
    stamp = path.with_name(path.name + native_build.STAMP_SUFFIX).read_text().strip()
    assert stamp == native_build.source_digest()


def _clean_copy(dest: Path) -> Path:
    """The repository as a fresh clone has it (no build products of this checkout)."""
    r = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:               # not a git checkout: the tree without build products
        shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns("*.so", "build", ".venv*", "*.egg-info",
                                                                  "__pycache__", ".git"))
        return dest
    for name in r.stdout.splitlines():
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


@pytest.mark.slow
def test_install_with_the_compiler_hidden_falls_back_to_pythonfmus_binary(tmp_path):
    """pip install with CC pointing nowhere: the install succeeds with neither compiled part,
    and building an FMU warns and carries pythonfmu's binary, which runs in a Python host."""
    source = _clean_copy(tmp_path / "src")
    target = tmp_path / "site"
    env = dict(os.environ, CC=str(tmp_path / "no-such-cc"), PIP_DISABLE_PIP_VERSION_CHECK="1")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                        str(source)], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert not list((target / "parafoil_cosim").rglob("*.so"))            # nothing compiled
    script = f"""
import sys, warnings, zipfile
sys.path.insert(0, {str(target)!r})
import parafoil_cosim.fmus.build as b
assert b.__file__.startswith({str(target)!r}), b.__file__
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    fmu = b.build_fmu("NDIController", {str(tmp_path / 'fmus')!r})
print("WARN", " | ".join(str(x.message) for x in w))
from fmpy import simulate_fmu
r = simulate_fmu(str(fmu), stop_time=0.1, output_interval=0.01, output=["delta_a"])
print("ROWS", len(r))
"""
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "carries pythonfmu's Linux binary" in r.stdout and "no C compiler" in r.stdout, r.stdout
    assert "ROWS 11" in r.stdout
    import pythonfmu
    prebuilt = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    with zipfile.ZipFile(tmp_path / "fmus" / "NDIController.fmu") as zf:
        assert zf.read("binaries/linux64/NDIController.so") == prebuilt.read_bytes()
