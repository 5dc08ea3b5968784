"""Navigation sensors and wind estimation: what the flight controller knows of the flight.

`SensorUnit` turns the plant's true state (the 18 names of `models.dynamics.STATE_NAMES`), the
true wind at the vehicle and the true air density into what a guided airdrop system measures
and estimates:

* GNSS (at the joint C): north and east position and the NED velocity, sampled at
  ``gnss_rate`` fixes per second and held between fixes, each fix available ``gnss_latency``
  after it was taken; white noise per fix on each axis plus a bias per axis drawn once per
  flight. 0 Hz means a fix at every communication step. The first fix is available at once
  (a receiver that had its fix before the release).
* Barometric height of the joint C: white noise per step plus a bias drawn once per flight
  (the altimeter zeroed on the field before the flight, with what is left of that).
* AHRS attitude: roll and pitch with white noise and a per-flight bias (``attitude_*``), yaw
  (heading, from the magnetometer) with its own (``heading_*``). One AHRS on the canopy
  (``_p`` names) and one on the payload (``_b`` names), each with its own draws.
* Gyros: white noise per step, a bias drawn once per flight that then drifts as a random walk
  (``gyro_drift``, the rate of change's density in rad/s per square-root second).
* Wind estimate (``wind_estimator``):
  - ``true``: the true wind at the vehicle (the upper bound of what guidance can know);
  - ``forecast``: the study's knowledge model, the terminal wind's magnitude and direction
    known before the flight (``forecast_wind_speed``, ``forecast_wind_from``) with a per-flight
    error, held all flight: the profile above the ground is not known;
  - ``in-flight``: the GNSS ground velocity is the wind plus the horizontal air velocity, the
    horizontal airspeed V_h along the measured canopy heading psi (the sideslip taken as zero):
    v_g = W + V_h (cos psi, sin psi). A Kalman filter on (W_n, W_e, V_h) takes each GNSS fix
    with the heading measured when the fix was taken; wind and airspeed are random walks
    (``wind_walk``, ``airspeed_walk``). It starts from the forecast wind and the airspeed
    model, the straight glide's horizontal airspeed ``airspeed_h`` at sea level scaled to the
    estimated density as 1/sqrt(rho), with a per-flight error. The heading changes of the
    turns make wind and airspeed separable; in a long straight glide the airspeed model
    holds the along-heading part. The vertical wind is not observable without air data: its
    estimate is 0 in both estimators but ``true``.
* Air density estimate (``density_from_height``): the US Standard Atmosphere on a standard day
  at the barometric height above the field (``field_elevation``); otherwise the true density.

Where the sensors sit. The NDI inner loop needs the canopy's yaw rate and heading. With the
seed's free joint the payload's yaw rate is conserved (no moment about the joint axis reaches
it), so a payload-mounted IMU never sees the canopy turn: the canopy carries its own AHRS, as
research systems do, and its readings feed the controller's canopy inputs. ``ahrs_mount =
"payload"`` models the other choice, a single AHRS on the payload whose readings stand for the
canopy's too: with a free joint the controller then flies on a heading that does not answer its
brake; with riser twist (a stiff joint) the payload follows the canopy with a lag.

Randomness. Each error source draws from its own PCG64 stream (spawned from ``seed`` by
`numpy.random.SeedSequence`), so a run is reproducible from its seed, switching one source off
leaves the others' draws unchanged, and the whole state (every stream's state, the biases, the
held and pending fixes, the wind filter) is plain data that `get_state` / `set_state` save and
restore exactly. The ideal suite passes everything through untouched and draws nothing.

Suites. `SUITES` holds ``ideal`` (no error), ``study`` (the NASA study's pilot: exact state,
the terminal wind known before the flight and held), ``typical`` (a guided airdrop system's
consumer GNSS, MEMS AHRS and barometer, the wind estimated in flight) and ``degraded`` (a
1 Hz receiver with a long latency, an unzeroed altimeter, an uncalibrated magnetometer). `SUITE_SOURCES` says for every figure whether it was read
(and where) or assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from .atmosphere import air_at_height
from .dynamics import IDX, N_STATES, RHO_RANGE
from .errors import ModelInputError
from .wind import wind_vector

DEG = math.pi / 180.0
RHO_SL = 1.225
ERROR_SOURCES = ("gnss", "baro", "attitude", "rates", "wind", "air")
WIND_ESTIMATORS = ("true", "forecast", "in-flight")
SUITE_NAMES = ("ideal", "study", "typical", "degraded")

# the channels of each sensor, by state name
GNSS_POSITION = ("x_n", "y_e")
GNSS_VELOCITY = ("u_c", "v_c", "w_c")
ATTITUDE = ("phi_p", "theta_p", "phi_b", "theta_b")
HEADING = ("psi_p", "psi_b")
RATES = ("p_p", "q_p", "r_p", "p_b", "q_b", "r_b")
CANOPY_AHRS = ("phi_p", "theta_p", "psi_p", "p_p", "q_p", "r_p")
PAYLOAD_AHRS = ("phi_b", "theta_b", "psi_b", "p_b", "q_b", "r_b")
AHRS_MOUNTS = ("canopy", "payload")


@dataclass(frozen=True)
class SensorSuite:
    """Error figures of a sensor set (SI units; standard deviations of Gaussian draws).

    gnss_rate [1/s] (fixes per second; 0: a fix every step), gnss_latency [s], gnss_position_sd [m] white per fix
    per axis, gnss_position_bias_sd [m] per flight per axis, gnss_velocity_sd [m/s] white per
    fix per axis; baro_sd [m] white per step, baro_bias_sd [m] per flight; attitude_sd /
    attitude_bias_sd [rad] roll and pitch; heading_sd / heading_bias_sd [rad]; gyro_sd [rad/s]
    white per step, gyro_bias_sd [rad/s] per flight, gyro_drift [rad/s] random walk of the
    bias (the standard deviation of its change over 1 s; over a time T it is gyro_drift
    sqrt(T / 1 s)); wind_estimator (WIND_ESTIMATORS), wind_walk [m/s] and airspeed_walk [m/s]
    (the in-flight filter's random walks, in the same sense), airspeed_error_sd [1]
    per flight (relative error of the airspeed model),
    forecast_speed_error_sd [1] (relative), forecast_direction_error_sd [rad]; density_from_height.
    """

    gnss_rate: float = 0.0
    gnss_latency: float = 0.0
    gnss_position_sd: float = 0.0
    gnss_position_bias_sd: float = 0.0
    gnss_velocity_sd: float = 0.0
    baro_sd: float = 0.0
    baro_bias_sd: float = 0.0
    attitude_sd: float = 0.0
    attitude_bias_sd: float = 0.0
    heading_sd: float = 0.0
    heading_bias_sd: float = 0.0
    gyro_sd: float = 0.0
    gyro_bias_sd: float = 0.0
    gyro_drift: float = 0.0
    wind_estimator: str = "true"
    wind_walk: float = 0.0
    airspeed_walk: float = 0.0
    airspeed_error_sd: float = 0.0
    forecast_speed_error_sd: float = 0.0
    forecast_direction_error_sd: float = 0.0
    density_from_height: bool = False

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "wind_estimator":
                if v not in WIND_ESTIMATORS:
                    raise ModelInputError(f"wind_estimator = {v!r}; expected one of {', '.join(WIND_ESTIMATORS)}")
            elif f.name == "density_from_height":
                if not isinstance(v, bool):
                    raise ModelInputError(f"density_from_height = {v!r}; expected true or false")
            else:
                lo, hi = FIGURE_RANGES[f.name]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi):
                    raise ModelInputError(f"sensor figure {f.name} = {v!r} is outside [{lo}, {hi}] "
                                          f"{FIGURE_UNITS[f.name]}")

    @property
    def is_ideal(self) -> bool:
        return self == IDEAL


# the source each figure belongs to (what `only_sources` keeps)
FIGURE_SOURCE = {
    "gnss_rate": "gnss", "gnss_latency": "gnss", "gnss_position_sd": "gnss", "gnss_position_bias_sd": "gnss",
    "gnss_velocity_sd": "gnss", "baro_sd": "baro", "baro_bias_sd": "baro", "attitude_sd": "attitude",
    "attitude_bias_sd": "attitude", "heading_sd": "attitude", "heading_bias_sd": "attitude", "gyro_sd": "rates",
    "gyro_bias_sd": "rates", "gyro_drift": "rates", "wind_estimator": "wind", "wind_walk": "wind", "airspeed_walk": "wind",
    "airspeed_error_sd": "wind", "forecast_speed_error_sd": "wind", "forecast_direction_error_sd": "wind",
    "density_from_height": "air",
}
FIGURE_UNITS = {
    "gnss_rate": "1/s", "gnss_latency": "s", "gnss_position_sd": "m", "gnss_position_bias_sd": "m",
    "gnss_velocity_sd": "m/s", "baro_sd": "m", "baro_bias_sd": "m", "attitude_sd": "rad",
    "attitude_bias_sd": "rad", "heading_sd": "rad", "heading_bias_sd": "rad", "gyro_sd": "rad/s",
    "gyro_bias_sd": "rad/s", "gyro_drift": "rad/s", "wind_walk": "m/s", "airspeed_walk": "m/s", "airspeed_error_sd": "1",
    "forecast_speed_error_sd": "1", "forecast_direction_error_sd": "rad",
}
# bounds of every numeric figure: beyond them no sensor (a 100 Hz GNSS, a 10 s latency)
FIGURE_RANGES = {
    "gnss_rate": (0.0, 100.0), "gnss_latency": (0.0, 10.0), "gnss_position_sd": (0.0, 1000.0),
    "gnss_position_bias_sd": (0.0, 1000.0), "gnss_velocity_sd": (0.0, 50.0), "baro_sd": (0.0, 1000.0),
    "baro_bias_sd": (0.0, 1000.0), "attitude_sd": (0.0, 0.5), "attitude_bias_sd": (0.0, 0.5),
    "heading_sd": (0.0, math.pi), "heading_bias_sd": (0.0, math.pi), "gyro_sd": (0.0, 1.0),
    "gyro_bias_sd": (0.0, 1.0), "gyro_drift": (0.0, 0.1), "wind_walk": (0.0, 10.0), "airspeed_walk": (0.0, 10.0),
    "airspeed_error_sd": (0.0, 0.5), "forecast_speed_error_sd": (0.0, 1.0),
    "forecast_direction_error_sd": (0.0, math.pi),
}
FIGURE_DESCRIPTIONS = {
    "gnss_rate": "GNSS fixes per second, held between fixes; 0: a fix every communication step",
    "gnss_latency": "delay from a GNSS fix to its use",
    "gnss_position_sd": "GNSS position noise per fix, each horizontal axis (standard deviation)",
    "gnss_position_bias_sd": "GNSS position bias drawn per flight, each horizontal axis (standard deviation)",
    "gnss_velocity_sd": "GNSS velocity noise per fix, each NED axis (standard deviation)",
    "baro_sd": "barometric height noise per step (standard deviation)",
    "baro_bias_sd": "barometric height bias drawn per flight (standard deviation)",
    "attitude_sd": "AHRS roll and pitch noise per step (standard deviation)",
    "attitude_bias_sd": "AHRS roll and pitch bias drawn per flight (standard deviation)",
    "heading_sd": "AHRS heading (magnetometer) noise per step (standard deviation)",
    "heading_bias_sd": "AHRS heading bias drawn per flight (standard deviation)",
    "gyro_sd": "gyro noise per step, each axis (standard deviation)",
    "gyro_bias_sd": "gyro bias drawn per flight, each axis (standard deviation)",
    "gyro_drift": "random walk of the gyro bias (standard deviation of its change over 1 s)",
    "wind_walk": "in-flight wind filter: random walk of the wind (standard deviation of its change over 1 s)",
    "airspeed_walk": "in-flight wind filter: random walk of the horizontal airspeed (standard deviation "
                     "of its change over 1 s)",
    "airspeed_error_sd": "relative error of the in-flight estimator's airspeed model drawn per flight "
                         "(standard deviation)",
    "forecast_speed_error_sd": "relative error of the forecast terminal wind speed drawn per flight "
                               "(standard deviation)",
    "forecast_direction_error_sd": "error of the forecast terminal wind direction drawn per flight "
                                   "(standard deviation)",
}

IDEAL = SensorSuite()
SUITES = {
    "ideal": IDEAL,
    # the NASA study's knowledge: every state exact, the terminal wind's magnitude and direction
    # known before the flight ("In all flights, the terminal magnitude and direction of the wind
    # were known by the pilot"), the profile above it not
    "study": SensorSuite(wind_estimator="forecast"),
    "typical": SensorSuite(
        gnss_rate=5.0, gnss_latency=0.2, gnss_position_sd=1.5, gnss_position_bias_sd=1.5, gnss_velocity_sd=0.1,
        baro_sd=0.5, baro_bias_sd=2.0, attitude_sd=0.5 * DEG, attitude_bias_sd=0.5 * DEG,
        heading_sd=1.0 * DEG, heading_bias_sd=3.0 * DEG, gyro_sd=0.05 * DEG, gyro_bias_sd=0.2 * DEG,
        gyro_drift=0.005 * DEG, wind_estimator="in-flight", wind_walk=0.05, airspeed_walk=0.02, airspeed_error_sd=0.05,
        forecast_speed_error_sd=0.2, forecast_direction_error_sd=15.0 * DEG, density_from_height=True),
    "degraded": SensorSuite(
        gnss_rate=1.0, gnss_latency=0.5, gnss_position_sd=4.0, gnss_position_bias_sd=4.0, gnss_velocity_sd=0.3,
        baro_sd=1.5, baro_bias_sd=8.3, attitude_sd=1.5 * DEG, attitude_bias_sd=2.0 * DEG,
        heading_sd=3.0 * DEG, heading_bias_sd=10.0 * DEG, gyro_sd=0.2 * DEG, gyro_bias_sd=1.0 * DEG,
        gyro_drift=0.02 * DEG, wind_estimator="in-flight", wind_walk=0.05, airspeed_walk=0.02, airspeed_error_sd=0.1,
        forecast_speed_error_sd=0.4, forecast_direction_error_sd=30.0 * DEG, density_from_height=True),
}
# where each figure of the typical and degraded suites comes from
SUITE_SOURCES = {
    "wind_estimator": "study: the NASA study, 'in all flights, the terminal magnitude and direction of the wind "
                      "were known by the pilot' (read); typical, degraded: a choice (estimated in flight)",
    "density_from_height": "a choice: a system without air data computes the density from its altimeter",
    "wind_walk": "a fit: chosen by flying the landing scenario on the typical suite in winds A-C (smallest "
                 "wind error and miss); degraded: the same filter",
    "airspeed_walk": "a fit: chosen with wind_walk, the same flights",
    "gyro_sd": "typical: MPU-6000/6050 product specification rev. 3.4, total RMS noise 0.05 deg/s at a "
               "100 Hz filter bandwidth (read); degraded: assumed",
    "baro_sd": "typical: BMP280 data sheet rev. 1.14, relative accuracy +-0.12 hPa = +-1 m, taken as "
               "two standard deviations (read); degraded: assumed",
    "baro_bias_sd": "degraded: BMP280 absolute accuracy +-1 hPa = 8.3 m at sea level, an altimeter not zeroed "
                    "on the field (read); typical: assumed (zeroed before the flight)",
}
ASSUMED = "assumed: no figure read"


def figure_source(name: str) -> str:
    """Where the typical and degraded values of figure `name` come from."""
    return SUITE_SOURCES.get(name, ASSUMED)


def suite(name: str, sources: str = "all", **overrides) -> SensorSuite:
    """The suite `name` (SUITE_NAMES) with only the error `sources` active (a comma-separated
    list of ERROR_SOURCES, or "all"; the other sources' figures are the ideal ones), then the
    figures of `overrides`."""
    key = name.strip().lower() if isinstance(name, str) else name
    if key not in SUITES:
        raise ModelInputError(f"sensor suite {name!r} does not exist; expected one of {', '.join(SUITE_NAMES)}")
    s = SUITES[key]
    active = parse_sources(sources)
    off = {f.name: getattr(IDEAL, f.name) for f in fields(SensorSuite) if FIGURE_SOURCE[f.name] not in active}
    s = replace(s, **off) if off else s
    unknown = sorted(set(overrides) - set(FIGURE_SOURCE))
    if unknown:
        raise ModelInputError(f"unknown sensor figure(s) {', '.join(unknown)}; known: {', '.join(FIGURE_SOURCE)}")
    return replace(s, **overrides) if overrides else s


def parse_sources(sources: str) -> frozenset:
    """The error sources of a comma-separated list ("all": every one, "none" or "": none)."""
    if not isinstance(sources, str):
        raise ModelInputError(f"error sources {sources!r}: expected text such as 'all' or 'gnss,wind'")
    text = sources.strip().lower()
    if text == "all":
        return frozenset(ERROR_SOURCES)
    if text in ("", "none"):
        return frozenset()
    names = [s.strip() for s in text.split(",")]
    bad = [s for s in names if s not in ERROR_SOURCES]
    if bad:
        raise ModelInputError(f"error sources {sources!r}: {', '.join(map(repr, bad))} unknown; expected 'all', "
                              f"'none' or a comma-separated list of {', '.join(ERROR_SOURCES)}")
    return frozenset(names)


def _figure(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ModelInputError(f"{name} = {value!r} is not a finite number")
    return float(value)


# the in-flight wind filter's model errors: the part of the ground velocity that
# W + V_h (cos psi, sin psi) does not explain (sideslip, the joint's motion about the canopy's
# path in turns), and the prior uncertainty of the wind beyond the forecast's own error. Not
# published figures: a fit, chosen by flying the landing scenario on the typical suite in four
# winds (profiles A-C) and keeping the values with the smallest wind error and miss
MODEL_VELOCITY_SD = 0.4     # m/s, in straight flight
# the model error is correlated in time (the payload swings for seconds): a fix brings the
# information of at most this much time, however often fixes come
MODEL_CORRELATION_TIME = 1.0  # s
TURN_VELOCITY_SD = 17.0     # m/s per rad/s of canopy yaw rate: 3 m/s at 10 deg/s
MODEL_WIND_SD = 1.0         # m/s

# the streams of random numbers, one per error source (the order fixes the spawned keys)
_STREAMS = ("gnss", "baro", "canopy_ahrs", "payload_ahrs", "canopy_gyro", "payload_gyro", "wind")


class _NormalStream:
    """The standard normal numbers of one PCG64 generator, drawn from it a block at a time (one
    numpy call a block instead of one a use). `Generator.standard_normal` gives the same numbers
    however the draws are split, so `take(n)` returns what drawing n at each use would; `state`
    is the generator's state after the numbers taken so far, as if none had been drawn ahead."""

    BLOCK = 256

    def __init__(self, generator):
        self.gen = generator
        self.start = generator.bit_generator.state      # the generator's state at buf[0]
        self.buf: list = []
        self.pos = 0

    def take(self, n: int) -> list:
        i = self.pos
        if i + n > len(self.buf):
            self._sync()
            self.buf = self.gen.standard_normal(max(n, self.BLOCK)).tolist()
            i = 0
        self.pos = i + n
        return self.buf[i:i + n]

    def _at_taken(self) -> None:
        """Put the generator where the numbers taken so far leave it."""
        if self.pos < len(self.buf):        # numbers drawn ahead: draw again only those taken
            self.gen.bit_generator.state = self.start
            if self.pos:
                self.gen.standard_normal(self.pos)

    def _sync(self) -> None:
        self._at_taken()
        self.start = self.gen.bit_generator.state
        self.buf, self.pos = [], 0

    @property
    def state(self) -> dict:
        if self.pos == len(self.buf):
            return self.gen.bit_generator.state
        ahead = self.gen.bit_generator.state
        self._at_taken()
        taken = self.gen.bit_generator.state
        self.gen.bit_generator.state = ahead
        return taken


class SensorUnit:
    """The sensors and the wind estimator of one flight (module docstring).

    measure(t, h, x, wind, rho) -> (x_meas, wind_est, rho_est): x the 18-state list at time t
    (the step's start), wind (north, east, down) m/s, rho kg/m3; call it once per
    communication step [t, t + h], in time order. The measurement is of time t.
    """

    def __init__(self, config: SensorSuite, seed: int = 0, airspeed_h: float = 10.31,
                 forecast_wind_speed: float = 0.0, forecast_wind_from: float = 0.0,
                 field_elevation: float = 0.0, ahrs_mount: str = "canopy"):
        if not isinstance(config, SensorSuite):
            raise ModelInputError(f"SensorUnit needs a SensorSuite, got {type(config).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ModelInputError(f"sensor seed = {seed!r}; expected a non-negative integer")
        self.config = config
        self.seed = seed
        self.airspeed_h = _figure("airspeed_h", airspeed_h)
        if self.airspeed_h <= 0.0:
            raise ModelInputError(f"airspeed_h = {airspeed_h!r} m/s: the airspeed model needs a positive airspeed")
        self.forecast = (_figure("forecast_wind_speed", forecast_wind_speed),
                         _figure("forecast_wind_from", forecast_wind_from))
        if self.forecast[0] < 0.0:
            raise ModelInputError(f"forecast_wind_speed = {forecast_wind_speed!r} m/s is negative")
        self.field_elevation = _figure("field_elevation", field_elevation)
        if ahrs_mount not in AHRS_MOUNTS:
            raise ModelInputError(f"ahrs_mount = {ahrs_mount!r}; expected one of {', '.join(AHRS_MOUNTS)}")
        self.ahrs_mount = ahrs_mount
        self.ideal = config.is_ideal and ahrs_mount == "canopy"
        self._rng = None
        if not self.ideal:
            self._start_streams()
        self._reset()

    # ----- set-up ---------------------------------------------------------------------------
    def _start_streams(self):
        import numpy as np
        children = np.random.SeedSequence(self.seed).spawn(len(_STREAMS))
        self._rng = {name: _NormalStream(np.random.Generator(np.random.PCG64(c)))
                     for name, c in zip(_STREAMS, children)}

    def _normal(self, stream: str, n: int) -> list:
        return self._rng[stream].take(n)

    def _reset(self):
        c = self.config
        self.fix = None               # the fix in use: [x_n, y_e, u_c, v_c, w_c, psi_p measured then]
        self.pending = []             # [(available at, fix)], oldest first
        self.next_fix = None          # time of the next fix to take
        self.kf_m = None              # in-flight filter: mean (W_n, W_e, V_sl) and covariance
        self.kf_P = None
        self.time = None
        if self.ideal:
            self.bias = {}
            self.gyro_bias = [0.0] * 6
            self.airspeed_factor = 1.0
            self.forecast_wind = wind_vector(*self.forecast)[:2]
            return
        # per-flight draws, each from its source's stream (always drawn, so that a figure's
        # value does not shift the others' noise)
        g = self._normal("gnss", 2)
        b = self._normal("baro", 1)
        ca = self._normal("canopy_ahrs", 3)
        pa = self._normal("payload_ahrs", 3)
        cg = self._normal("canopy_gyro", 3)
        pg = self._normal("payload_gyro", 3)
        w = self._normal("wind", 3)
        self.bias = {"x_n": c.gnss_position_bias_sd * g[0], "y_e": c.gnss_position_bias_sd * g[1],
                     "h": c.baro_bias_sd * b[0],
                     "phi_p": c.attitude_bias_sd * ca[0], "theta_p": c.attitude_bias_sd * ca[1],
                     "psi_p": c.heading_bias_sd * ca[2],
                     "phi_b": c.attitude_bias_sd * pa[0], "theta_b": c.attitude_bias_sd * pa[1],
                     "psi_b": c.heading_bias_sd * pa[2]}
        self.gyro_bias = [c.gyro_bias_sd * v for v in cg + pg]
        self.airspeed_factor = 1.0 + c.airspeed_error_sd * w[0]
        speed, wind_from = self.forecast
        if c.wind_estimator != "true":
            speed = max(0.0, speed * (1.0 + c.forecast_speed_error_sd * w[1]))
            wind_from = wind_from + c.forecast_direction_error_sd * w[2]
        self.forecast_wind = wind_vector(speed, wind_from)[:2]

    def initial_wind_estimate(self, wind) -> tuple:
        """The wind estimate before the first measurement: the true wind (north, east, down) for
        the ideal suite and the `true` estimator, else the forecast (the vertical wind 0)."""
        if self.ideal or self.config.wind_estimator == "true":
            return tuple(wind)
        return self.forecast_wind[0], self.forecast_wind[1], 0.0

    def _fix_period(self, h) -> float:
        """Time between GNSS fixes [s]: 1 / gnss_rate, or the communication step h at rate 0."""
        return 1.0 / self.config.gnss_rate if self.config.gnss_rate > 0.0 else h

    # ----- one step -------------------------------------------------------------------------
    def measure(self, t: float, h: float, x, wind, rho):
        if self.ideal:
            return list(x), tuple(wind), rho
        c = self.config
        if self.time is not None and t < self.time:
            raise ModelInputError(f"sensors: measurement at t = {t:.6g} s before the last one at {self.time:.6g} s")
        out = list(x)
        bias = self.bias
        for stream, names in (("canopy_ahrs", ("phi_p", "theta_p", "psi_p")),
                              ("payload_ahrs", ("phi_b", "theta_b", "psi_b"))):
            n = self._normal(stream, 3)
            for k, name in enumerate(names):
                sd = c.heading_sd if k == 2 else c.attitude_sd
                out[IDX[name]] = x[IDX[name]] + bias[name] + sd * n[k]
        sq = math.sqrt(h) * c.gyro_drift
        for stream, base in (("canopy_gyro", 0), ("payload_gyro", 3)):
            n = self._normal(stream, 6)
            for k in range(3):
                name = RATES[base + k]
                gb = self.gyro_bias[base + k]
                out[IDX[name]] = x[IDX[name]] + gb + c.gyro_sd * n[k]
                self.gyro_bias[base + k] = gb + sq * n[3 + k]
        n = self._normal("baro", 1)
        out[IDX["h"]] = x[IDX["h"]] + bias["h"] + c.baro_sd * n[0]
        new_fix = self._gnss(t, h, x, out[IDX["psi_p"]])
        fix = self.fix
        out[IDX["x_n"]], out[IDX["y_e"]] = fix[0], fix[1]
        out[IDX["u_c"]], out[IDX["v_c"]], out[IDX["w_c"]] = fix[2], fix[3], fix[4]
        if self.ahrs_mount == "payload":
            # no AHRS on the canopy: its attitude and rates are read from the payload's
            for p, b in zip(CANOPY_AHRS, PAYLOAD_AHRS):
                out[IDX[p]] = out[IDX[b]]
        rho_est = self._density(out[IDX["h"]]) if c.density_from_height else rho
        wind_est = self._wind(h, new_fix, wind, rho_est, out)
        self.time = t
        return out, wind_est, rho_est

    def _gnss(self, t, h, x, psi_meas) -> bool:
        """Take a fix if one is due, release those whose latency has passed; True when the
        fix in use changed. A fix: [x_n, y_e, u_c, v_c, w_c, canopy heading measured then]."""
        c = self.config
        eps = 1e-9 * max(1.0, abs(t))
        if self.next_fix is None:
            self.next_fix = t
        if t >= self.next_fix - eps:
            n = self._normal("gnss", 5)
            bias = self.bias
            fix = [x[IDX["x_n"]] + bias["x_n"] + c.gnss_position_sd * n[0],
                   x[IDX["y_e"]] + bias["y_e"] + c.gnss_position_sd * n[1],
                   x[IDX["u_c"]] + c.gnss_velocity_sd * n[2],
                   x[IDX["v_c"]] + c.gnss_velocity_sd * n[3],
                   x[IDX["w_c"]] + c.gnss_velocity_sd * n[4], psi_meas]
            self.pending.append((self.next_fix + c.gnss_latency, fix))
            period = self._fix_period(h)
            # the next fix instant after t (a step longer than the period skips fixes)
            k = max(1, math.floor((t - self.next_fix + eps) / period) + 1)
            self.next_fix += k * period
        changed = False
        while self.pending and self.pending[0][0] <= t + eps:
            self.fix = self.pending.pop(0)[1]
            changed = True
        if self.fix is None:               # the first fix: available at once
            self.fix = self.pending.pop(0)[1]
            changed = True
        return changed

    def _density(self, h_meas):
        rho = air_at_height(max(0.0, h_meas), self.field_elevation).rho
        return min(max(rho, RHO_RANGE[0]), RHO_RANGE[1])

    def _wind(self, h, new_fix, wind, rho_est, out):
        c = self.config
        if c.wind_estimator == "true":
            return tuple(wind)
        if c.wind_estimator == "forecast":
            return self.forecast_wind[0], self.forecast_wind[1], 0.0
        if self.kf_m is None:
            self._start_filter()
        m, P = self.kf_m, self.kf_P
        # predict: random walks of the wind and of the sea-level horizontal airspeed
        qw, qv = c.wind_walk ** 2 * h, c.airspeed_walk ** 2 * h
        P[0][0] += qw
        P[1][1] += qw
        P[2][2] += qv
        if new_fix:
            self._update(self.fix, rho_est, out[IDX["r_p"]], self._fix_period(h))
        return m[0], m[1], 0.0

    def _start_filter(self):
        c = self.config
        speed = self.forecast[0]
        sd_w = MODEL_WIND_SD + speed * (c.forecast_speed_error_sd + c.forecast_direction_error_sd)
        sd_v = max(MODEL_VELOCITY_SD, c.airspeed_error_sd * self.airspeed_h)
        self.kf_m = [self.forecast_wind[0], self.forecast_wind[1], self.airspeed_h * self.airspeed_factor]
        self.kf_P = [[sd_w * sd_w, 0.0, 0.0], [0.0, sd_w * sd_w, 0.0], [0.0, 0.0, sd_v * sd_v]]

    def _update(self, fix, rho_est, r_meas, period):
        """Kalman update with the fix's horizontal ground velocity z = W + k V_sl (cos psi, sin psi),
        k = sqrt(rho_sl / rho): the measurement is linear in (W_n, W_e, V_sl). r_meas: the measured
        canopy yaw rate; period: the time between fixes."""
        m, P = self.kf_m, self.kf_P
        k = math.sqrt(RHO_SL / rho_est)
        psi = fix[5]
        H = ((1.0, 0.0, k * math.cos(psi)), (0.0, 1.0, k * math.sin(psi)))
        # the model's error grows in turns (the canopy slows and sideslips): the measured yaw
        # rate weights the fix down
        c = self.config
        r = (c.gnss_velocity_sd ** 2 + (MODEL_VELOCITY_SD ** 2 + (TURN_VELOCITY_SD * r_meas) ** 2)
             * max(1.0, MODEL_CORRELATION_TIME / period))
        PH = [[sum(P[i][j] * H[a][j] for j in range(3)) for a in range(2)] for i in range(3)]   # P H^T
        S = [[sum(H[a][i] * PH[i][b] for i in range(3)) + (r if a == b else 0.0) for b in range(2)]
             for a in range(2)]
        det = S[0][0] * S[1][1] - S[0][1] * S[1][0]
        Si = ((S[1][1] / det, -S[0][1] / det), (-S[1][0] / det, S[0][0] / det))
        K = [[PH[i][0] * Si[0][b] + PH[i][1] * Si[1][b] for b in range(2)] for i in range(3)]
        nu = [fix[2 + a] - sum(H[a][j] * m[j] for j in range(3)) for a in range(2)]
        for i in range(3):
            m[i] += K[i][0] * nu[0] + K[i][1] * nu[1]
        # P - K S K^T (symmetric by construction)
        KS = [[K[i][0] * S[0][b] + K[i][1] * S[1][b] for b in range(2)] for i in range(3)]
        for i in range(3):
            for j in range(3):
                P[i][j] -= KS[i][0] * K[j][0] + KS[i][1] * K[j][1]

    # ----- state ----------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything that evolves, as plain JSON-serialisable values."""
        if self.ideal:
            return {"ideal": True}
        return {"rng": {k: g.state for k, g in self._rng.items()},
                "bias": dict(self.bias), "gyro_bias": list(self.gyro_bias),
                "airspeed_factor": self.airspeed_factor, "forecast_wind": list(self.forecast_wind),
                "fix": None if self.fix is None else list(self.fix),
                "pending": [[a, list(f)] for a, f in self.pending], "next_fix": self.next_fix,
                "kf_m": None if self.kf_m is None else list(self.kf_m),
                "kf_P": None if self.kf_P is None else [list(r) for r in self.kf_P], "time": self.time}

    def set_state(self, state: dict) -> None:
        """Restore `get_state`'s data; everything is checked before anything changes."""
        from .turbulence import validate_pcg64_state
        if not isinstance(state, dict):
            raise ModelInputError(f"sensor state must be a dict, got {type(state).__name__}")
        if self.ideal:
            if state != {"ideal": True}:
                raise ModelInputError("sensor state is not an ideal suite's ({'ideal': True})")
            return
        keys = {"rng", "bias", "gyro_bias", "airspeed_factor", "forecast_wind", "fix", "pending", "next_fix",
                "kf_m", "kf_P", "time"}
        if set(state) != keys:
            raise ModelInputError(f"sensor state has keys {sorted(state)}; expected {sorted(keys)}")
        rng = state["rng"]
        if not isinstance(rng, dict) or set(rng) != set(_STREAMS):
            raise ModelInputError(f"sensor state 'rng' must map the streams {', '.join(_STREAMS)} to PCG64 states")
        rng = {k: validate_pcg64_state(v) for k, v in rng.items()}

        def numbers(name, v, n):
            if not isinstance(v, (list, tuple)) or len(v) != n:
                raise ModelInputError(f"sensor state {name!r} = {v!r:.100}: expected {n} numbers")
            return [_figure(f"sensor state {name}", x) for x in v]

        bias = state["bias"]
        if not isinstance(bias, dict) or set(bias) != set(self.bias):
            raise ModelInputError(f"sensor state 'bias' must have the keys {sorted(self.bias)}")
        bias = {k: _figure(f"sensor state bias {k}", v) for k, v in bias.items()}
        gyro_bias = numbers("gyro_bias", state["gyro_bias"], 6)
        factor = _figure("sensor state airspeed_factor", state["airspeed_factor"])
        forecast = tuple(numbers("forecast_wind", state["forecast_wind"], 2))
        fix = None if state["fix"] is None else numbers("fix", state["fix"], 6)
        pending = state["pending"]
        if not isinstance(pending, list) or len(pending) > 10000:
            raise ModelInputError("sensor state 'pending' must be a list of [time, fix] (at most 10000)")
        items = []
        for p in pending:
            if not isinstance(p, (list, tuple)) or len(p) != 2:
                raise ModelInputError(f"sensor state 'pending' items must be [time, fix]; got {p!r:.100}")
            items.append((_figure("sensor state pending time", p[0]), numbers("pending fix", p[1], 6)))
        pending = items
        next_fix = None if state["next_fix"] is None else _figure("sensor state next_fix", state["next_fix"])
        kf_m = None if state["kf_m"] is None else numbers("kf_m", state["kf_m"], 3)
        kf_P = state["kf_P"]
        if (kf_m is None) != (kf_P is None):
            raise ModelInputError("sensor state: the filter's 'kf_m' and 'kf_P' are both set or both null")
        if kf_P is not None:
            if not isinstance(kf_P, list) or len(kf_P) != 3:
                raise ModelInputError("sensor state 'kf_P' must be a 3 x 3 list of numbers")
            kf_P = [numbers("kf_P row", row, 3) for row in kf_P]
        time = None if state["time"] is None else _figure("sensor state time", state["time"])
        import numpy as np
        gens = {}
        for k, s in rng.items():
            bg = np.random.PCG64()
            bg.state = s
            gens[k] = _NormalStream(np.random.Generator(bg))
        self._rng, self.bias, self.gyro_bias = gens, bias, gyro_bias
        self.airspeed_factor, self.forecast_wind, self.fix = factor, forecast, fix
        self.pending, self.next_fix, self.time = pending, next_fix, time
        self.kf_m, self.kf_P = kf_m, kf_P


__all__ = ["SensorSuite", "SensorUnit", "SUITES", "SUITE_NAMES", "ERROR_SOURCES", "WIND_ESTIMATORS", "suite",
           "parse_sources", "figure_source", "N_STATES"]
