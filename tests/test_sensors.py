"""The sensor unit (models.sensors, models.sensors_component, Sensors.fmu) and its systems.

Oracles: the declared error figures (a standard deviation is what the draws must show), the
arithmetic of a sample-and-hold receiver with a latency, the random walk's variance growing
linearly in time, the geometry of a steady turn (the ground velocity traces a circle of radius
the airspeed about the wind, so wind and airspeed are both observable), the US Standard
Atmosphere 1976 density at 1000 m (1.1117 kg/m3, NOAA-S/T 76-1562 table I), and the system
without the sensor unit (the ideal suite must reproduce it bit for bit).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from test_fmu_parafoil import FMI_DISCARD, Host

from parafoil_cosim.models import sensors as sn
from parafoil_cosim.models.dynamics import IDX, STATE_NAMES
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.sensors_component import GLIDE_AIRSPEED_H, SensorsComponent
from parafoil_cosim.orchestration import master
from parafoil_cosim.orchestration.runspec import SystemError_, load_system, system_from_dict
from parafoil_cosim.orchestration.scenarios import load_scenario

DEG = math.pi / 180.0
H = 0.01


def _state(**values):
    x = [0.0] * len(STATE_NAMES)
    x[IDX["h"]] = 500.0
    for k, v in values.items():
        x[IDX[k]] = v
    return x


def _only(**figures):
    """A suite with nothing but `figures`."""
    return sn.SensorSuite(**figures)


# ----- the model ----------------------------------------------------------------------------------

def test_the_ideal_suite_passes_everything_through_and_draws_nothing():
    u = sn.SensorUnit(sn.SUITES["ideal"], seed=5)
    x = [0.1 * i - 0.3 for i in range(len(STATE_NAMES))]
    meas, wind, rho = u.measure(0.0, H, x, (1.5, -2.0, 0.25), 1.1)
    assert meas == x and meas is not x and wind == (1.5, -2.0, 0.25) and rho == 1.1
    assert u.get_state() == {"ideal": True}


def test_gnss_samples_and_holds_at_its_rate_and_releases_each_fix_after_its_latency():
    # a ramp x_n = t: the value seen at t is the one of the last fix instant k / rate whose
    # release time k / rate + latency has passed; the first fix is there at once
    u = sn.SensorUnit(_only(gnss_rate=2.0, gnss_latency=0.3))
    seen = {}
    for k in range(200):
        t = k * H
        meas, _, _ = u.measure(t, H, _state(x_n=t, u_c=1.0), (0.0, 0.0, 0.0), 1.225)
        seen[round(t, 2)] = meas[IDX["x_n"]]
    assert seen[0.0] == 0.0 and seen[0.29] == 0.0 and seen[0.3] == 0.0
    assert seen[0.79] == 0.0 and seen[0.8] == pytest.approx(0.5) and seen[1.29] == pytest.approx(0.5)
    assert seen[1.3] == pytest.approx(1.0) and seen[1.99] == pytest.approx(1.5)


def test_the_noise_and_the_bias_have_the_declared_standard_deviations():
    sd = {"gnss_position_sd": 2.0, "gnss_velocity_sd": 0.2, "baro_sd": 0.7, "attitude_sd": 0.5 * DEG,
          "heading_sd": 1.5 * DEG, "gyro_sd": 0.1 * DEG}
    u = sn.SensorUnit(_only(**sd), seed=11)
    n = 20000
    err = {k: [] for k in ("x_n", "u_c", "h", "phi_p", "psi_p", "r_p", "q_b")}
    x = _state(x_n=10.0, u_c=9.0, phi_p=0.1, psi_p=1.0, r_p=0.2, q_b=-0.1)
    for k in range(n):
        meas, _, _ = u.measure(k * H, H, x, (0.0, 0.0, 0.0), 1.225)
        for name in err:
            err[name].append(meas[IDX[name]] - x[IDX[name]])
    expected = {"x_n": 2.0, "u_c": 0.2, "h": 0.7, "phi_p": 0.5 * DEG, "psi_p": 1.5 * DEG, "r_p": 0.1 * DEG,
                "q_b": 0.1 * DEG}
    for name, s in expected.items():
        e = np.asarray(err[name])
        assert np.std(e) == pytest.approx(s, rel=0.03), name     # 20000 draws: 0.5 % s.e.
        assert abs(np.mean(e)) < 4 * s / math.sqrt(n), name
    # biases: one draw per flight, so across flights
    means = []
    for seed in range(400):
        u = sn.SensorUnit(_only(baro_bias_sd=3.0, heading_bias_sd=2.0 * DEG), seed=seed)
        meas, _, _ = u.measure(0.0, H, x, (0.0, 0.0, 0.0), 1.225)
        means.append((meas[IDX["h"]] - x[IDX["h"]], meas[IDX["psi_p"]] - x[IDX["psi_p"]]))
    means = np.asarray(means)
    assert np.std(means[:, 0]) == pytest.approx(3.0, rel=0.12)
    assert np.std(means[:, 1]) == pytest.approx(2.0 * DEG, rel=0.12)


def test_the_gyro_bias_is_a_random_walk_whose_variance_grows_linearly():
    drift, T = 0.01 * DEG, 4.0
    finals = []
    for seed in range(300):
        u = sn.SensorUnit(_only(gyro_drift=drift), seed=seed)
        for k in range(int(T / H) + 1):
            meas, _, _ = u.measure(k * H, H, _state(), (0.0, 0.0, 0.0), 1.225)
        finals.append(meas[IDX["r_p"]])
    # after T seconds the bias has the variance drift^2 T / (1 s)
    assert np.std(finals) == pytest.approx(drift * math.sqrt(T), rel=0.12)


def test_each_error_source_draws_from_its_own_stream():
    x = _state(x_n=3.0, psi_p=0.4)
    a = sn.SensorUnit(sn.suite("typical"), seed=3)
    b = sn.SensorUnit(sn.suite("typical", "gnss"), seed=3)
    for k in range(50):
        ma, _, _ = a.measure(k * H, H, x, (0.0, 0.0, 0.0), 1.225)
        mb, _, _ = b.measure(k * H, H, x, (0.0, 0.0, 0.0), 1.225)
        assert ma[IDX["x_n"]] == mb[IDX["x_n"]]                  # the same GNSS draws
        assert mb[IDX["psi_p"]] == x[IDX["psi_p"]] != ma[IDX["psi_p"]]


def test_sources_keep_only_their_figures():
    t = sn.SUITES["typical"]
    s = sn.suite("typical", "wind,baro")
    assert s.baro_sd == t.baro_sd and s.wind_estimator == "in-flight" and s.gnss_rate == 0.0
    assert s.heading_sd == 0.0 and s.gyro_sd == 0.0 and s.density_from_height is False
    assert sn.suite("typical", "none").is_ideal
    assert sn.suite("typical", "all") == t


def test_the_in_flight_filter_finds_wind_and_airspeed_in_a_steady_turn():
    # ground velocity = wind + airspeed along the heading; in a steady turn it traces a circle of
    # radius V about W, so both are observable from GNSS and heading alone
    W, V, rate = (-5.0, 2.0), 9.0, 12.0 * DEG
    u = sn.SensorUnit(_only(wind_estimator="in-flight", wind_walk=0.05, airspeed_walk=0.01),
                      airspeed_h=10.31, forecast_wind_speed=0.0)
    for k in range(int(2 * 360.0 / 12.0 / H)):                   # two turns
        t = k * H
        psi = rate * t
        x = _state(psi_p=psi, u_c=W[0] + V * math.cos(psi), v_c=W[1] + V * math.sin(psi))
        _, wind, _ = u.measure(t, H, x, (0.0, 0.0, 0.0), 1.225)
    assert wind[0] == pytest.approx(W[0], abs=0.15) and wind[1] == pytest.approx(W[1], abs=0.15)
    assert wind[2] == 0.0
    assert u.kf_m[2] == pytest.approx(V, abs=0.15)


def test_the_forecast_is_the_terminal_wind_and_is_held():
    u = sn.SensorUnit(_only(wind_estimator="forecast"), forecast_wind_speed=5.0, forecast_wind_from=90.0 * DEG)
    for k in range(3):
        _, wind, _ = u.measure(k * H, H, _state(), (9.0, 9.0, 1.0), 1.225)
        assert wind[0] == pytest.approx(0.0, abs=1e-12) and wind[1] == pytest.approx(-5.0) and wind[2] == 0.0
    assert sn.SUITES["study"] == _only(wind_estimator="forecast")


def test_the_density_estimate_is_the_standard_atmosphere_at_the_barometric_height():
    u = sn.SensorUnit(_only(density_from_height=True), field_elevation=400.0)
    _, _, rho = u.measure(0.0, H, _state(h=600.0), (0.0, 0.0, 0.0), 1.0)
    assert rho == pytest.approx(1.1117, abs=2e-4)


def test_save_and_restore_continue_bit_for_bit():
    def fly(u, k0, n):
        out = []
        for k in range(k0, k0 + n):
            t = k * H
            x = _state(x_n=10 * t, u_c=10.0, psi_p=0.3 * t, r_p=0.3, h=500 - 3 * t)
            meas, wind, rho = u.measure(t, H, x, (-4.0, 1.0, 0.0), 1.2)
            out.append((tuple(meas), wind, rho))
        return out

    a = sn.SensorUnit(sn.suite("degraded"), seed=9, forecast_wind_speed=4.0)
    fly(a, 0, 137)
    saved = json.loads(json.dumps(a.get_state()))
    expected = fly(a, 137, 300)
    b = sn.SensorUnit(sn.suite("degraded"), seed=1, forecast_wind_speed=4.0)
    b.set_state(saved)
    assert fly(b, 137, 300) == expected


def test_a_refused_state_changes_nothing():
    a = sn.SensorUnit(sn.suite("typical"), seed=2)
    a.measure(0.0, H, _state(), (0.0, 0.0, 0.0), 1.225)
    before = a.get_state()
    bad = dict(before, gyro_bias=[0.0] * 5)
    with pytest.raises(ModelInputError, match="gyro_bias"):
        a.set_state(bad)
    bad = dict(before, fix=[0.0, 0.0, 0.0, 0.0, float("nan"), 0.0])
    with pytest.raises(ModelInputError, match="not a finite number"):
        a.set_state(bad)
    assert a.get_state() == before


def test_bad_settings_are_refused_naming_them():
    with pytest.raises(ModelInputError, match="'precise'.*ideal, study, typical, degraded"):
        sn.suite("precise")
    with pytest.raises(ModelInputError, match="'gps'.*gnss, baro, attitude, rates, wind, air"):
        sn.suite("typical", "gnss,gps")
    c = SensorsComponent()
    c.set("gnss_rate", -0.5)
    with pytest.raises(ModelInputError, match=r"gnss_rate = -0.5 1/s is neither -1 \(the suite's value\)"):
        c.initialize(0.0)
    c = SensorsComponent()
    c.set("suite", "typical")
    c.set("airspeed_h", 200.0)
    c.initialize(0.0)                                   # a range end is a valid value


def test_the_default_airspeed_model_is_the_built_in_vehicles_glide():
    from parafoil_cosim.models.guidance import _glide_plant
    from parafoil_cosim.models.vehicle import default_vehicle
    glide = _glide_plant(default_vehicle(), 0.0, 1.225)
    assert GLIDE_AIRSPEED_H == pytest.approx(glide.ground_speed, abs=0.006)


def test_a_figure_overrides_the_suite_and_minus_one_keeps_it():
    c = SensorsComponent()
    c.set("suite", "typical")
    c.set("gnss_rate", 1.0)
    cfg = c.config()
    assert cfg.gnss_rate == 1.0 and cfg.baro_sd == sn.SUITES["typical"].baro_sd
    c.set("wind_estimator", "forecast")
    c.set("density_from_height", 0)
    cfg = c.config()
    assert cfg.wind_estimator == "forecast" and cfg.density_from_height is False


# ----- systems ------------------------------------------------------------------------------------

def test_the_sensor_system_feeds_the_controller_only_through_the_sensors():
    s = load_system("parafoil-ndi-sensors")
    fed = s.fed
    for name in STATE_NAMES:
        assert fed[f"controller.{name}"] == f"sensors.{name}_meas"
        assert fed[f"sensors.{name}"] == f"parafoil.{name}"
    for name in ("wind_n", "wind_e", "wind_d", "rho"):
        assert fed[f"controller.{name}"] == f"sensors.{name}_est"
        assert fed[f"sensors.{name}"] == f"wind.{name}"
    assert load_system("default").order == ("wind", "controller", "parafoil")


def test_a_suffix_that_matches_no_output_is_refused():
    doc = {"name": "x", "components": {"sensors": "Sensors", "controller": "NDIController"},
           "connect_by_name": [["sensors", "controller", "_measured"]]}
    with pytest.raises(SystemError_, match="no output of sensors is named an input of controller followed "
                                           "by '_measured'"):
        system_from_dict(doc)


@pytest.fixture(scope="module")
def landings():
    """The 'landing' scenario on the default system and on the sensor system (ideal and typical)."""
    base = load_scenario("landing").with_overrides(backend="direct")
    with_unit = load_scenario("landing-sensors").with_overrides(backend="direct")
    ideal = with_unit.with_overrides(sets=["sensors.suite=ideal", "parafoil.brake_time_constant=0",
                                           "parafoil.brake_rate_max=0", "parafoil.brake_dead_band=0"])
    return master.run(base), master.run(ideal), master.run(with_unit)


def test_the_ideal_suite_reproduces_the_system_without_the_unit_bit_for_bit(landings):
    base, ideal, _ = landings
    assert np.array_equal(base.time, ideal.time)
    for c in base.columns:
        assert np.array_equal(base[c], ideal[c]), c


def test_the_typical_suite_flies_on_what_it_measures(landings):
    _, ideal, typical = landings
    # the 5 Hz receiver: the measured position changes once every 20 steps, the true one every step
    changes = np.flatnonzero(np.diff(typical["sensors.x_n_meas"][1:]) != 0.0)
    assert len(changes) > 100 and set(np.diff(changes)) == {20}
    assert np.all(np.diff(typical["parafoil.x_n"][:200]) != 0.0)
    # its touchdown differs from the ideal one: the controller flew on the measurements
    assert ideal["parafoil.x_n"][-1] != typical["parafoil.x_n"][-1]
    err = typical["sensors.psi_p_meas"] - typical["parafoil.psi_p"]
    assert 0.0 < np.std(err) < 5 * DEG
    # the brake actuator lags the command: never further than its rate limit allows per step
    da = typical["parafoil.delta_a_actual"]
    assert np.max(np.abs(np.diff(da))) <= 0.5 * H + 1e-12
    assert typical["parafoil.h"][-1] < 9.1 + 0.1                 # it lands


@pytest.mark.slow
def test_fmu_and_direct_backends_agree_with_the_sensor_unit(built_fmus):
    spec = load_scenario("landing-sensors").with_overrides(stop="40 s")
    fmu_dir = str(built_fmus["Sensors"].parent)
    a = master.run(spec.with_overrides(backend="direct"))
    b = master.run(spec.with_overrides(backend="fmu", fmus=fmu_dir))
    for c in a.columns:
        assert np.array_equal(a[c], b[c]), c


# ----- the FMU ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fmu(built_fmus):
    return built_fmus["Sensors"]


def test_model_description_validates_and_describes_every_variable(fmu):
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.coSimulation.modelIdentifier == "Sensors"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert [v.name for v in md.modelVariables] == [v.name for v in SensorsComponent.VARIABLES]
    for v in md.modelVariables:
        assert v.description.strip(), v.name
        if v.type == "Real":
            assert v.unit, v.name


def test_simulate_fmu_alone_measures_its_start_values(fmu):
    r = simulate_fmu(str(fmu), stop_time=1.0, output_interval=0.1,
                     start_values={"suite": "typical", "h": 300.0}, output=["h_meas", "x_n_meas", "rho_est"])
    assert np.all(np.abs(r["h_meas"][1:] - 300.0) < 10.0) and np.std(r["h_meas"][1:]) > 0.0
    # density: the standard atmosphere near 300 m (1.1901 kg/m3 at 300 m, NOAA-S/T 76-1562)
    assert np.all(np.abs(r["rho_est"][1:] - 1.1901) < 0.002)


def test_bad_inputs_are_refused_naming_the_value(fmu):
    with Host(fmu) as host:
        host.init(suite="typical")
        host.fmu.doStep(0.0, H)
        host.set(rho=3.0)
        with pytest.raises(FMICallException) as exc:
            host.fmu.doStep(H, H)
        assert exc.value.status == FMI_DISCARD
        assert any("rho = 3.0 kg/m3" in m and "[0.05, 2.0]" in m for m in host.errors())


def test_fmu_state_save_restore_continues_bit_for_bit(fmu):
    names = [n + "_meas" for n in STATE_NAMES] + ["wind_n_est", "wind_e_est"]

    def run(host, k0, n):
        vrs = host.vr(*names)
        rows = []
        for k in range(k0, k0 + n):
            host.set(x_n=0.1 * k, psi_p=0.01 * k, u_c=10.0)
            host.fmu.doStep(k * H, H)
            rows.append(host.fmu.getReal(vrs))
        return np.array(rows)

    with Host(fmu, "a") as a:
        a.init(suite="degraded", seed=4, forecast_wind_speed=5.0)
        run(a, 0, 57)
        state = a.fmu.getFMUState()
        data = a.fmu.serializeFMUState(state)
        expected = run(a, 57, 80)
        a.fmu.setFMUState(state)
        a.fmu.freeFMUState(state)
        again = run(a, 57, 80)
    assert np.array_equal(expected, again)
    with Host(fmu, "b") as b:
        b.init(suite="degraded", seed=4, forecast_wind_speed=5.0)
        restored = b.fmu.deSerializeFMUstate(data)
        b.fmu.setFMUState(restored)
        b.fmu.freeFMUState(restored)
        assert np.array_equal(expected, run(b, 57, 80))


def test_the_parawing_with_ideal_sensors_is_the_parawing_without_them():
    from dataclasses import replace
    base = load_scenario("parawing-heading").with_overrides(backend="direct", stop="30 s")
    with_unit = replace(base, system=load_system("parawing-ndi-sensors"))
    a, b = master.run(base), master.run(with_unit)
    assert "sensors.psi_p_meas" in b.columns
    for c in a.columns:
        assert np.array_equal(a[c], b[c]), c


def test_the_landing_campaign_sets_each_knowledge_levels_suite_winch_and_forecast():
    from parafoil_cosim.models.wind import nasa_profile
    from parafoil_cosim.orchestration.campaign import load_campaign, with_grid
    c = load_campaign("landing-accuracy")
    assert [v for n, v in c.grid if n == "knowledge"] == [["ideal"]]     # the default: one level
    c = with_grid(c, ["knowledge=ideal,study,typical,degraded"])
    winch = {"ideal": (0.0, 0.0, 0.0), "study": (0.0, 0.0, 0.0), "typical": (0.1, 0.5, 0.002),
             "degraded": (0.3, 0.2, 0.01)}
    heights, speeds = nasa_profile("A")
    seen = set()
    for i in range(16):
        f = c.factors(i)
        level = f["knowledge"]
        seen.add(level)
        assert f["sensors.suite"] == level
        assert (f["parafoil.brake_time_constant"], f["parafoil.brake_rate_max"],
                f["parafoil.brake_dead_band"]) == winch[level]
        assert f["sensors.forecast_wind_from"] == f["wind.wind_from"]
        if f["wind.profile"] == "A":
            # the terminal wind: the table's profile A interpolated at the touchdown height 9.1 m
            assert f["sensors.forecast_wind_speed"] == pytest.approx(np.interp(9.1, heights, speeds), rel=1e-12)
    assert seen == set(winch)


def test_a_payload_mounted_ahrs_reports_the_payloads_attitude_for_the_canopy():
    u = sn.SensorUnit(sn.SUITES["ideal"], ahrs_mount="payload")
    x = _state(psi_p=1.0, r_p=0.2, phi_p=0.1, psi_b=3.0, r_b=0.0, phi_b=-0.05)
    meas, _, _ = u.measure(0.0, H, x, (0.0, 0.0, 0.0), 1.225)
    assert (meas[IDX["psi_p"]], meas[IDX["r_p"]], meas[IDX["phi_p"]]) == (3.0, 0.0, -0.05)
    assert meas[IDX["psi_b"]] == 3.0 and meas[IDX["x_n"]] == x[IDX["x_n"]]
    with pytest.raises(ModelInputError, match="ahrs_mount = 'riser'"):
        sn.SensorUnit(sn.SUITES["ideal"], ahrs_mount="riser")


def test_a_stream_drawn_ahead_gives_the_numbers_and_state_of_drawing_each_use_in_turn():
    """The sensors draw their noise a block at a time: the numbers, and the state a saved FMU
    carries, are those of a generator that draws each use's count when it is used (numpy's
    Generator, directly), across blocks, saves and restores."""
    import numpy as np
    from parafoil_cosim.models.sensors import _NormalStream

    counts = np.random.default_rng(7).integers(1, 7, size=300).tolist()
    plain = np.random.Generator(np.random.PCG64(123))
    stream = _NormalStream(np.random.Generator(np.random.PCG64(123)))
    for k, n in enumerate(counts):
        assert stream.take(n) == plain.standard_normal(n).tolist()
        if k % 37 == 0:
            assert stream.state == plain.bit_generator.state
        if k == 150:                                  # a restore mid-block, as set_state does
            bg = np.random.PCG64()
            bg.state = stream.state
            stream = _NormalStream(np.random.Generator(bg))
    assert stream.state == plain.bit_generator.state
