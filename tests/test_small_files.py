"""Files users name are read only when they are regular files of a sane size (models.files).

/dev/zero never ends, a named pipe blocks whoever opens it, a directory is not a file: a
vehicle file or a wind table naming one is refused at once, naming the file and what was
expected, and so is a file larger than the cap (a vehicle file is a few kB). Through the FMUs
the refusal fails initialization with that message.
"""

from __future__ import annotations

import os
import signal

import pytest

from parafoil_cosim.models import files, vehicle as vehicle_mod, wind
from parafoil_cosim.models.errors import ModelInputError, VehicleFileError
from parafoil_cosim.models.vehicle import DEFAULT_VEHICLE_FILE, load_vehicle

from test_fmu_parafoil import FMI_ERROR, Host  # noqa: E402  (tests/ is on sys.path)


@pytest.fixture(autouse=True)
def no_hang():
    """A read that blocks would hang the suite: fail it after a few seconds instead."""
    def alarm(*_):
        raise TimeoutError("the read blocked")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture
def fifo(tmp_path):
    p = tmp_path / "pipe.toml"
    os.mkfifo(p)
    return p


def _big(path, size):
    with open(path, "wb") as f:
        f.truncate(size)                 # sparse: no disk used
    return path


@pytest.mark.parametrize("load, error, what", [
    (load_vehicle, VehicleFileError, "vehicle file"),
    (wind.load_wind_table, ModelInputError, "wind table"),
])
def test_devices_pipes_and_directories_are_refused_naming_the_file(load, error, what, fifo, tmp_path):
    for path, kind in (("/dev/zero", "a character device"), (fifo, "a named pipe"),
                       (tmp_path, "a directory")):
        with pytest.raises(error) as exc:
            load(path)
        msg = str(exc.value)
        assert what in msg and str(path) in msg and kind in msg and "expected a regular file" in msg, msg


def test_a_file_larger_than_the_cap_is_refused_without_reading_it(tmp_path):
    cap = vehicle_mod.MAX_VEHICLE_FILE_BYTES
    with pytest.raises(VehicleFileError, match=rf"has {cap + 1} bytes; expected at most {cap} bytes"):
        load_vehicle(_big(tmp_path / "huge.toml", cap + 1))
    big = wind.MAX_TABLE_FILE_BYTES
    with pytest.raises(ModelInputError, match=rf"wind table .*huge.csv.* has {big + 1} bytes"):
        wind.load_wind_table(_big(tmp_path / "huge.csv", big + 1))
    assert DEFAULT_VEHICLE_FILE.stat().st_size * 20 < cap        # generous for a real one
    load_vehicle(DEFAULT_VEHICLE_FILE)


def test_a_file_that_grows_while_it_is_read_is_refused(tmp_path, monkeypatch):
    path = tmp_path / "grows.toml"
    path.write_bytes(b"x" * 100)
    real = os.fstat

    class Small:
        def __init__(self, st):
            self.st_mode, self.st_size = st.st_mode, 10     # what it was when it was checked
    monkeypatch.setattr(files.os, "fstat", lambda fd: Small(real(fd)))
    with pytest.raises(ModelInputError, match="grew beyond 50 bytes"):
        files.read_small_file(path, "test file", 50)
    assert files.read_small_file(path, "test file", 100) == b"x" * 100


def test_text_that_is_not_utf8_is_refused_naming_the_file(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(b"name = \"caf\xe9\"\n")
    with pytest.raises(VehicleFileError, match=r"latin1.toml' is not UTF-8 text \(byte 11\)"):
        load_vehicle(p)


def test_missing_files_say_so():
    with pytest.raises(VehicleFileError, match="does not exist"):
        load_vehicle("/nonexistent/v.toml")
    with pytest.raises(ModelInputError, match="cannot be read"):
        wind.load_wind_table("/nonexistent/w.csv")


@pytest.mark.parametrize("model, parameter, extra", [
    ("Parafoil9DOF", "vehicle_file", {}),
    ("NDIController", "onboard_vehicle_file", {}),
    ("WindAtmosphere", "table_file", {"profile": "table"}),
])
def test_through_the_fmus_a_device_fails_initialization_naming_it(built_fmus, model, parameter, extra):
    with Host(built_fmus[model], model) as host:
        host.fmu.setupExperiment(startTime=0.0)
        host.fmu.enterInitializationMode()
        host.set(**extra, **{parameter: "/dev/zero"})
        from fmpy.fmi1 import FMICallException
        with pytest.raises(FMICallException) as exc:
            host.fmu.exitInitializationMode()
        assert exc.value.status == FMI_ERROR
        assert any("'/dev/zero' is a character device" in m for m in host.errors()), host.errors()


def test_a_package_file_is_found_in_the_first_folder_of_the_package_path_that_holds_it(tmp_path, monkeypatch):
    """The FMUs of a build share one package, each adding its copy's folder to the package's
    path; the folder it was first imported from may be gone. A package file then comes from
    the first folder that still holds it, and where none does, the message names its place in
    the first folder."""
    import sys
    import types

    gone, second, third = tmp_path / "gone" / "pkg", tmp_path / "b" / "pkg", tmp_path / "c" / "pkg"
    for folder in (second, third):
        (folder / "data").mkdir(parents=True)
        (folder / "data" / "table.csv").write_text(folder.parent.name)
    pkg = types.ModuleType("pfc_models_test")
    pkg.__path__ = [str(gone), str(second), str(third)]
    monkeypatch.setitem(sys.modules, "pfc_models_test", pkg)
    assert files.package_file("pfc_models_test", "data", "table.csv") == second / "data" / "table.csv"
    assert files.package_file("pfc_models_test", "data", "other.csv") == gone / "data" / "other.csv"
    # the installed package: its one folder
    assert files.package_file("parafoil_cosim.models", "data", wind.NASA_PROFILE_FILE.name) == wind.NASA_PROFILE_FILE
