"""Vehicle files: every number has a source and a unit, and broken files are refused by field."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from parafoil_cosim.models.errors import VehicleFileError
from parafoil_cosim.models.vehicle import DEFAULT_VEHICLE_FILE, load_vehicle, vehicle_from_dict

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def _doc():
    with open(DEFAULT_VEHICLE_FILE, "rb") as fh:
        return tomllib.load(fh)


def test_default_vehicle_loads_with_sources():
    v = load_vehicle()
    assert v.m_b == 135.0 and v.mu == pytest.approx(math.radians(9.0))
    assert all(src.strip() for src in v.sources.values())
    # the payload class the seed's joint-force plots imply: 120-135 kg
    assert 120.0 <= v.m_b <= 135.0


def test_default_tables_stall_like_a_ram_air_canopy():
    """A zero-brake CL maximum (the stall) at 8-18 deg with the L/D peak before it, drag rising
    all the way to 80 deg, where every brake level has the drag of a plate across the flow."""
    from parafoil_cosim.models.trim import stall_angle
    v = load_vehicle()
    cl, cd = v.tables.CL[0], v.tables.CD[0]
    a_stall = math.degrees(stall_angle(v))
    assert 8.0 <= a_stall <= 18.0
    ld = [a / b for a, b in zip(cl, cd)]
    assert math.degrees(v.tables.alpha[ld.index(max(ld))]) < a_stall
    assert all(b >= a for a, b in zip(cd[20:], cd[21:]))         # 0 .. 80 deg
    assert all(row[-1] > 3.0 * row[20] for row in v.tables.CD)   # every brake level: plate drag at 80
    assert max(cl[-10:]) < max(cl[:40])                          # deep stall: lift falls at last


def _broken(mutate):
    doc = _doc()
    mutate(doc)
    return doc


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["payload"]["mass"].update(value=-135.0), "payload.mass"),
    (lambda d: d["aero"].pop("Cn_r"), "aero.Cn_r"),
    (lambda d: d["canopy"]["chord"].update(value=3000.0), "canopy.chord"),          # mm given as m
    (lambda d: d["canopy"]["rigging_angle"].update(unit="rad"), "canopy.rigging_angle"),  # 9 rad
    (lambda d: d["canopy"]["span"].update(unit="ft"), "canopy.span"),
    (lambda d: d["aero"]["Cm_q"].update(value=float("nan")), "aero.Cm_q"),
    (lambda d: d["payload"]["inertia"].update(value=[[1, 0, 0], [0, 1, 0], [0, 0, 5]]), "payload.inertia"),
    (lambda d: d["aero"]["CL_da"].pop("source"), "aero.CL_da"),
    (lambda d: d["aero"]["tables"]["alpha_deg"].__setitem__(5, -30.0), "alpha_deg"),
    (lambda d: d["aero"]["tables"]["CD_half"].pop(), "CD_half"),
])
def test_broken_vehicle_file_is_refused_naming_the_field(mutate, field):
    with pytest.raises(VehicleFileError, match=field.replace(".", r"\.")):
        vehicle_from_dict(_broken(mutate))


def test_missing_and_unparsable_files_are_clear(tmp_path):
    with pytest.raises(VehicleFileError, match="does not exist"):
        load_vehicle(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[payload\nmass = 3")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(bad)


def test_a_vehicle_file_rewritten_between_loads_is_read_anew(tmp_path):
    """Within one process: the file as it is at each load, even rewritten at once with a
    value of the same length (the same size, and within the file system's time stamp
    resolution); broken after a good load, it is refused."""
    text = DEFAULT_VEHICLE_FILE.read_text()
    f = tmp_path / "v.toml"
    f.write_text(text)
    first = load_vehicle(f)
    assert first.m_b == 135.0
    assert "value = 135.0" in text
    f.write_text(text.replace("value = 135.0", "value = 125.0", 1))
    assert load_vehicle(f).m_b == 125.0
    f.write_text(text)
    assert load_vehicle(f).m_b == 135.0
    f.write_text(text.replace("value = 135.0", "value = -35.0", 1))
    with pytest.raises(VehicleFileError, match="payload.mass"):
        load_vehicle(f)


def test_angles_in_degrees_or_radians_agree():
    doc = _doc()
    doc["canopy"]["rigging_angle"] = {"value": math.radians(9.0), "unit": "rad", "source": "test"}
    ref = load_vehicle()
    doc["aero"]["CY_beta"] = {"value": ref.CY_beta * math.pi / 180, "unit": "1/deg", "source": "test"}
    v = vehicle_from_dict(doc)
    assert v.mu == pytest.approx(ref.mu) and v.CY_beta == pytest.approx(ref.CY_beta)


# ----- the trim command ------------------------------------------------------------------------

def _cli(*args):
    return subprocess.run([sys.executable, "-m", "parafoil_cosim.orchestration.cli", *args],
                          capture_output=True, text=True, timeout=120)


def test_trim_cli_json_has_the_documented_keys():
    r = _cli("trim", "--delta-a", "0.24", "--mu", "9", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("alpha_p_deg", "beta_p_deg", "airspeed", "gamma_deg", "turn_rate_deg_s", "stable",
                "eigenvalues"):
        assert key in d
    assert d["turn_rate_deg_s"] == pytest.approx(15.66, rel=0.1)
    assert all(len(e) == 2 for e in d["eigenvalues"])


def test_trim_cli_table_and_bad_input():
    r = _cli("trim")
    assert r.returncode == 0 and "glide angle gamma" in r.stdout
    r = _cli("trim", "--delta-a", "0.5")
    assert r.returncode == 2
    assert "delta_a = 0.5" in r.stderr and "Traceback" not in r.stderr
    r = _cli("trim", "--mu", "nan")
    assert r.returncode == 2 and "nan" in r.stderr
