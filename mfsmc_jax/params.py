"""Parameter pytrees with documented defaults (AR.Drone 2.0, paper sections 4.1-4.3).

Every physical value, gain and threshold is a float leaf of a ``NamedTuple``, so a sweep can
``vmap`` over any of them without recompiling. Everything that changes the *shape* of the
computation (which controller runs, the control rate, the flight duration, RK4 substeps, the
delay-buffer length, the differentiator order) lives in the static, hashable :class:`SimConfig`.

Parameters are addressed by dotted paths, ``group.field`` (``plant.mass``, ``delay.input``,
``pid.phi.kp``, ``trajectory.z.steps.0.amp``); :func:`get_path` and :func:`replace_path` read and
write them, and :data:`LIMITS` states the allowed range of each, for config validation.

Sources of the defaults are given beside each group; ``docs/model.md`` explains the choices
where the paper is silent or wrong.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

# --------------------------------------------------------------------------------------------
# Physical plant


class QuadParams(NamedTuple):
    """Rigid body, drag and rotors of the AR.Drone 2.0 (Li, TU Delft MSc 2014).

    The true plant mass is ``mass * mass_scale`` and its inertias ``I * inertia_scale``; the
    controllers' nominal model (:class:`ModelParams`) does not follow the scales, which is how a
    sweep expresses model uncertainty.
    """

    mass: float = 0.429  # kg
    Ix: float = 2.237568e-3  # kg m^2
    Iy: float = 2.985236e-3  # kg m^2
    Iz: float = 4.80374e-3  # kg m^2
    arm: float = 0.1785  # m, centre to rotor
    cf: float = 8.048e-6  # N/(rad/s)^2, rotor thrust coefficient
    ct: float = 2.423e-7  # N m/(rad/s)^2, rotor torque coefficient
    g: float = 9.81  # m/s^2
    kt: float = 0.25  # kg/s, linear translational drag A_x = kt xd / m (Luukkonen 2011)
    kr: float = 5.567e-4  # N m s^2, quadratic rotational drag A_p = kr phid|phid| / Ix
    kt_axial: float = 0.0  # kg/s, extra linear drag along the body z axis (body-frame form, docs/model.md §1)
    kr_lin: float = 0.0  # N m s, linear roll and pitch rate damping A_p += kr_lin phid / Ix (rotor drag)
    t_max: float = 2.4  # N, per-rotor thrust limit (about 2.3x hover thrust per rotor)
    mass_scale: float = 1.0  # true mass / nominal mass
    inertia_scale: float = 1.0  # true inertia / nominal inertia (all three axes)


class ActuatorParams(NamedTuple):
    """Per-rotor first-order thrust lag ``Tdot = (Tcmd - T) / tau`` (paper 4.2)."""

    tau: float = 0.25  # s


class DelayParams(NamedTuple):
    """Transport delay between controller output and actuator input (paper 4.3)."""

    input: float = 0.003  # s; any value >= 0 up to SimConfig.max_delay, not a multiple of 1/rate


class SensorParams(NamedTuple):
    """Sensor rates, noise and gyro bias (paper 4.3, docs/model.md §3).

    The paper states noise as a "variance" in the signal's own units; the units say these are
    standard deviations, and they are used as such. ``noise_scale`` multiplies every sigma.
    """

    gyro_rate: float = 200.0  # Hz
    acc_rate: float = 200.0  # Hz
    mag_rate: float = 200.0  # Hz
    sonar_rate: float = 25.0  # Hz
    gyro_sigma: float = 3.49e-3  # rad/s
    acc_sigma: float = 1.5e-4  # g (multiplied by plant.g)
    mag_sigma: float = 1.0e-3  # rad, on the yaw signal
    sonar_sigma: float = 0.004  # m (3 sigma = 1.2 cm)
    gyro_bias_phi: float = 0.01  # rad/s
    gyro_bias_theta: float = 0.01  # rad/s
    gyro_bias_psi: float = 0.01  # rad/s
    gyro_bias_scale: float = 1.0  # multiplies the three biases (one axis to sweep them together)
    noise_scale: float = 1.0  # multiplies every sigma


class EstimatorParams(NamedTuple):
    """State estimator time constants (paper 4.1) and the differentiator's Lipschitz bound."""

    alt_tau: float = 0.1  # s, low-pass on the ultrasonic range
    cf_tau: float = 1.0  # s, complementary filters (Eq. 17)
    angacc_tau: float = 0.1  # s, filtered derivative of the gyro rates
    smd_L: float = 5.0  # m/s^3 for order 2: bound on |z_hat'''| in Levant's differentiator


# --------------------------------------------------------------------------------------------
# What the controllers believe


class ModelParams(NamedTuple):
    """The controllers' nominal model: what a designer would measure, not the true plant.

    ``uncertainty`` is the fraction used for the input-gain bounds of the sliding mode laws
    (``b_l = b_nom (1 - u)``, ``b_u = b_nom (1 + u)``). ``tau`` is the actuator time constant the
    controllers assume (0.3 s against the plant's 0.25 s, paper 4.2), ``delay`` the delay they
    assume.
    """

    mass: float = 0.429  # kg
    Ix: float = 2.237568e-3  # kg m^2
    Iy: float = 2.985236e-3  # kg m^2
    Iz: float = 4.80374e-3  # kg m^2
    g: float = 9.81  # m/s^2
    tau: float = 0.3  # s
    delay: float = 0.003  # s
    uncertainty: float = 0.2  # fraction, in [0, 1)
    kt: float = 0.25  # kg/s, the translational drag the reference filter assumes (plant.kt's default)


class PIDAxis(NamedTuple):
    """One discrete PID: ``u = kp e + ki int(e) + kd (c r' - D)`` on the estimate ``y``, with
    ``e = r - y``, ``r'`` the reference's analytic rate and ``D`` a filtered rate of the DOF.

    ``tau_d`` is the time constant of the derivative's filter. Two weights in [0, 1] set the
    structure (``controllers/pid.py``):

    * ``rate_weight`` ``c``, the derivative's set-point weight (the two-degree-of-freedom PID):
      1 differentiates the error, with the same reference rate the sliding laws read; 0
      differentiates the measurement only, which lags a ramp by ``(kd / kp) r'`` until the
      integrator catches up. It changes the reference path only, not the loop.
    * ``measured_rate`` ``w``, where ``D`` comes from: 0 the filtered difference of the estimate
      ``y``; 1 the estimator's rate output filtered the same way (the gyro for the angles, the
      sliding-mode differentiator for z: the rate the sliding laws read). For roll and pitch it
      changes the loop, since the angle estimate lags the true angle (docs/model.md §4) and the
      gyro does not.

    Both 0 is the plain PID on the estimate (the first release's structure). The integrator is
    clamped so the output stays inside the channel's actuator limits (conditional integration,
    anti-windup).
    """

    kp: float
    ki: float
    kd: float
    tau_d: float = 0.01  # s
    rate_weight: float = 0.0  # c, dimensionless in [0, 1]
    measured_rate: float = 0.0  # w, dimensionless in [0, 1]


class PIDParams(NamedTuple):
    """Gains for the four PIDs (z, phi, theta, psi); defaults :data:`DEFAULT_PID`."""

    z: PIDAxis
    phi: PIDAxis
    theta: PIDAxis
    psi: PIDAxis


class SlidingParams(NamedTuple):
    """Gains of the sliding mode laws (paper section 2.2; docs/model.md §5).

    ``lam`` is the sliding-surface slope of ``S = xt' + lam xt`` [1/s] (Eq. 2, n = 2) and the
    rate of the boundary-layer dynamics ``phi' = K - lam phi`` (Eq. 8); ``sigma`` bounds the
    relative error of the estimated term (Eqs. 5, 11; for the model-based law, of the nominal
    drift); ``eta`` is the reaching margin of the sliding condition. ``phi_min`` keeps the
    boundary layer strictly positive (units of S: m/s for z, rad/s for the angles).
    """

    lam: float = 1.0  # 1/s
    sigma: float = 0.5
    eta: float = 0.15
    phi_min: float = 1e-6


class HOSMParams(NamedTuple):
    """Levant's quasi-continuous model-free HOSM (paper 2.1, ref [18]; Levant 2005).

    Each channel applies ``u = c - alpha h Psi_r(s, s', ...)`` with ``s = x - x_d``, ``c`` and
    ``h`` the centre and half-width of the channel's range (thrust ``[0, 4 t_max]``, moments
    symmetric), and ``Psi_r`` in ``[-1, 1]``. The relay gain alpha is a fraction of the range:
    ``alpha_z`` for thrust (it must exceed ``|c - m g| / h``, about 0.13, to hold hover at all),
    ``alpha_att`` for the three moments. ``beta`` weighs ``|s|^{(r-1)/r}`` against the
    derivatives.
    """

    alpha_z: float = 0.3
    alpha_att: float = 0.1
    beta: float = 1.0


# --------------------------------------------------------------------------------------------
# Scenario


class Step(NamedTuple):
    """Smooth step of ``amp`` starting at ``t0``, lasting ``duration`` (quintic, C2)."""

    t0: float
    duration: float
    amp: float


class Ramp(NamedTuple):
    """Constant rate ``rate`` between ``t0`` and ``t1``; corners rounded over ``blend`` seconds."""

    t0: float
    t1: float
    rate: float
    blend: float = 0.5


class Sine(NamedTuple):
    """``amp sin(2 pi freq (t - t0))`` between ``t0`` and ``t1``, faded in and out over ``fade``."""

    t0: float
    t1: float
    amp: float
    freq: float
    fade: float = 1.0


class DofTrajectory(NamedTuple):
    """Desired trajectory of one DOF: ``base`` plus the sum of its components."""

    base: float = 0.0
    steps: tuple[Step, ...] = ()
    ramps: tuple[Ramp, ...] = ()
    sines: tuple[Sine, ...] = ()


class Trajectory(NamedTuple):
    """Desired z [m], phi, theta, psi [rad]. x and y are not controlled (no guidance loop)."""

    z: DofTrajectory
    phi: DofTrajectory
    theta: DofTrajectory
    psi: DofTrajectory


def default_trajectory() -> Trajectory:
    """The documented default scenario (the paper does not publish its trajectories).

    10 s, starting in hover at 1 m: climb 0.5 m (1-3 s) and descend again (6.5-8.5 s); a 0.1 rad
    roll pulse (1.5-3 s up, 4.5-6 s down); a 0.05 rad, 0.2 Hz pitch sine (3.5-8.5 s, faded over
    1 s); a 0.1 rad/s yaw ramp (2-5 s, 0.3 rad in all). Every angle reference is constant from
    8.5 s on, so the end of the flight shows the steady-state attitude offsets the paper discusses.
    The pace suits the closed-loop bandwidth that the 0.25 s rotor lag allows (about 1 rad/s).
    """
    return Trajectory(
        z=DofTrajectory(base=1.0, steps=(Step(1.0, 2.0, 0.5), Step(6.5, 2.0, -0.5))),
        phi=DofTrajectory(steps=(Step(1.5, 1.5, 0.1), Step(4.5, 1.5, -0.1))),
        theta=DofTrajectory(sines=(Sine(3.5, 8.5, 0.05, 0.2, 1.0),)),
        psi=DofTrajectory(ramps=(Ramp(2.0, 5.0, 0.1, 0.5),)),
    )


def hover_trajectory(z: float = 1.0) -> Trajectory:
    """Constant hover at altitude ``z`` with zero attitude."""
    return Trajectory(DofTrajectory(base=z), DofTrajectory(), DofTrajectory(), DofTrajectory())


class InitialOffsets(NamedTuple):
    """Initial true state minus the reference at t = 0 (units of each DOF and its rate)."""

    z: float = 0.0
    phi: float = 0.0
    theta: float = 0.0
    psi: float = 0.0
    zd: float = 0.0
    phid: float = 0.0
    thetad: float = 0.0
    psid: float = 0.0


class MetricParams(NamedTuple):
    """Evaluation window of the RMS metrics and the divergence thresholds.

    A flight diverges at the first tick where the true state is non-finite, |phi| or |theta|
    exceeds ``tilt_limit``, an Euler rate exceeds ``rate_limit`` (a spin the plant model, which
    takes Euler rates for body rates, no longer describes), or |z - z_ref| exceeds
    ``z_error_limit``; from then on its plant is frozen and nothing more is accumulated.
    """

    eval_start: float = 0.0  # s
    eval_end: float = math.inf  # s
    tilt_limit: float = 1.2  # rad
    z_error_limit: float = 5.0  # m
    rate_limit: float = 50.0  # rad/s
    final_window: float = 1.5  # s, for the oscillation index; the default scenario is still from 8.5 s
    growth_window: float = 1.0  # s, windows of the envelope growth fit (metrics.py)
    growth_span: float = 0.5  # fraction: the growth fit uses the windows of the flight's last half
    growth_min_windows: float = 8.0  # quiet windows a growth fit needs (fewer: growth is NaN)


# --------------------------------------------------------------------------------------------
# Everything together


class Params(NamedTuple):
    """All float parameters of one flight, grouped as the dotted paths name them."""

    plant: QuadParams
    actuator: ActuatorParams
    delay: DelayParams
    sensors: SensorParams
    estimator: EstimatorParams
    model: ModelParams
    pid: PIDParams
    mfsmc: SlidingParams
    smc: SlidingParams
    hosm: HOSMParams
    trajectory: Trajectory
    initial: InitialOffsets
    metrics: MetricParams
    # Plugin laws' gains, ``laws.<law>.<gain>`` (a :func:`record` of records, one per law of the
    # scenario's plugins: mfsmc_jax.controllers.plugins); empty, and in no digest, without plugins.
    laws: Any = ()


# Levant's recursive-form differentiator gains lambda_0, lambda_1, ... (Levant 2003): they bound
# the differentiator's order, so SimConfig.smd_order <= MAX_SMD_ORDER (estimator.smd_step).
LEVANT_GAINS = (1.1, 1.5, 2.0, 3.0, 5.0, 8.0)
MAX_SMD_ORDER = len(LEVANT_GAINS) - 1

FEEDBACK_MODES = ("estimated", "true")
REFERENCE_FILTERS = ("none", "estimator")
BOUNDARY_LAYERS = ("paper", "slotine")
HOSM_ORDERS = (2, 3)
# The plant's attitude dynamics (SimConfig.kinematics, mfsmc_jax.flight.plant): the paper's model,
# Euler rates taken for body rates, or the exact rigid body.
KINEMATICS = ("euler_rates", "rigid_body")
YAW_SENSORS = ("magnetometer", "gyro")
ALTITUDE_SENSORS = ("range", "barometer")
DEFAULT_VEHICLE = "ardrone2"


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static settings: a change here means a new compile.

    Attributes:
        controller: control law name (see :mod:`mfsmc_jax.controllers`).
        control_rate: controller, estimator and delay-buffer rate [Hz] (paper: 400 Hz).
        duration: flight length [s]; the flight has ``round(duration * control_rate)`` ticks.
        substeps: RK4 steps per piece of a control period (each period is split in two at the
            instant the delayed command switches). 1 is enough; see ``tests/test_plant.py``.
        max_delay: largest input delay the buffer can hold [s]; ``delay.input`` may not exceed it.
        smd_order: order n of the sliding-mode differentiator (2 gives zd and zdd).
        feedback: ``"estimated"`` (the paper's estimator) or ``"true"`` (perfect state knowledge,
            for checking a control law apart from the estimator).
        boundary_layer: ``"paper"`` (Eq. 8 read literally, ``K - phi' = lam phi``) or
            ``"slotine"`` (Slotine & Li: the layer follows K evaluated on the desired trajectory).
        hosm_order: relative degree r assumed by the HOSM law (2 or 3).
        reference_filter: ``"none"`` (every law reads the desired trajectory) or ``"estimator"``
            (it reads the trajectory passed through the estimator's nominal model, a
            two-degree-of-freedom option for any law: :mod:`mfsmc_jax.flight.prefilter`).
        kinematics: the plant's attitude dynamics: ``"euler_rates"`` (the paper's Eq. 16, Euler
            rates taken for body rates) or ``"rigid_body"`` (Euler's equations in the body rates
            with the exact ZYX kinematics; the gyro then measures the body rates):
            :mod:`mfsmc_jax.flight.plant`, docs/model.md §1.1.
        yaw_sensor: what corrects the yaw estimate: ``"magnetometer"`` (the complementary filter
            of Eq. 17) or ``"gyro"`` (no magnetometer: yaw is the integrated gyro rate).
        altitude_sensor: what measures z: ``"range"`` (a downward range sensor, ultrasonic or
            time-of-flight: the slant range ``z / (cos phi cos theta)``) or ``"barometer"``
            (``z`` itself); either is the ``sonar`` slot of :mod:`mfsmc_jax.flight.sensors`.
        vehicle: the vehicle file the scenario started from (:mod:`mfsmc_jax.vehicles`); a label
            for manifests, not compared or hashed (the vehicle's constants are parameters, so
            vehicles share compiled kernels).
    """

    controller: str = "pid"
    control_rate: float = 400.0
    duration: float = 10.0
    substeps: int = 1
    max_delay: float = 0.02
    smd_order: int = 2
    feedback: str = "estimated"
    boundary_layer: str = "paper"
    hosm_order: int = 2
    reference_filter: str = "none"
    kinematics: str = "euler_rates"
    yaw_sensor: str = "magnetometer"
    altitude_sensor: str = "range"
    vehicle: str = dataclasses.field(default=DEFAULT_VEHICLE, compare=False)

    @property
    def dt(self) -> float:
        return 1.0 / self.control_rate

    @property
    def n_ticks(self) -> int:
        return int(round(self.duration * self.control_rate))

    @property
    def buffer_len(self) -> int:
        """Commands kept for the delay: enough for ``max_delay`` plus the one before it."""
        return int(math.floor(self.max_delay * self.control_rate + 1e-9)) + 2


# SimConfig fields added after the release whose folders the tests keep (tests/test_plugins.py),
# with their defaults: the layouts and digests of a scenario or sweep (config.scenario_dict,
# Sweep.resolved) leave a field out while it has that value, so those folders keep their digests.
LATER_SETTINGS = {
    "kinematics": "euler_rates",
    "yaw_sensor": "magnetometer",
    "altitude_sensor": "range",
    "vehicle": DEFAULT_VEHICLE,
}


def config_fields(config: SimConfig) -> dict[str, Any]:
    """``config``'s fields as a dict, less the :data:`LATER_SETTINGS` at their defaults."""
    out = dataclasses.asdict(config)
    return {k: v for k, v in out.items() if k not in LATER_SETTINGS or v != LATER_SETTINGS[k]}


DEFAULT_PID = PIDParams(
    z=PIDAxis(
        kp=0.5269197581031173,
        ki=0.07024408735999939,
        kd=1.0805475901154689,
        tau_d=0.01,
        rate_weight=1.0,
        measured_rate=0.0,
    ),
    phi=PIDAxis(
        kp=0.005634354442913433,
        ki=0.0014273775981550648,
        kd=0.014418303304810318,
        tau_d=0.01,
        rate_weight=1.0,
        measured_rate=0.0,
    ),
    theta=PIDAxis(
        kp=0.007517035334678154,
        ki=0.0019043260323735565,
        kd=0.01923608046076756,
        tau_d=0.01,
        rate_weight=1.0,
        measured_rate=0.0,
    ),
    psi=PIDAxis(
        kp=0.004651903060508846,
        ki=0.0005729960297389039,
        kd=0.010324627817948436,
        tau_d=0.01,
        rate_weight=1.0,
        measured_rate=0.0,
    ),
)
"""The default PID gains: ``controllers.pid_design.loop_shaped_pid(default_params())``, stored
(the design takes seconds; ``tests/test_pid_design.py`` regenerates and compares them). Each
channel is designed on the loop the controller closes (rotor lag, delay, sensor holds, the
estimator) for phase margin >= 45 deg, gain margins >= 6 dB both ways and no closed-loop mode
slower than 5 s; the derivative acts on the error (``rate_weight = 1``) and is taken from the
estimate (``measured_rate = 0``). Not redesigned when
``model`` changes: set ``pid.design`` in the scenario for that."""


# SimConfig fields added after the record layout was fixed: a manifest writes them only where
# they differ from these defaults, so the digests of every earlier scenario stay what they were.
def default_params() -> Params:
    """The paper's simulation conditions (docs/model.md §1-5) with the default scenario."""
    model = ModelParams()
    return Params(
        plant=QuadParams(),
        actuator=ActuatorParams(),
        delay=DelayParams(),
        sensors=SensorParams(),
        estimator=EstimatorParams(),
        model=model,
        pid=DEFAULT_PID,
        mfsmc=SlidingParams(),
        smc=SlidingParams(),
        hosm=HOSMParams(),
        trajectory=default_trajectory(),
        initial=InitialOffsets(),
        metrics=MetricParams(),
    )


def ideal_conditions(params: Params) -> Params:
    """The same flight without noise, gyro bias or delay, and with fast, known actuators.

    Used to check that a control law works at all before the paper's imperfections are added.
    """
    s = params.sensors._replace(noise_scale=0.0, gyro_bias_phi=0.0, gyro_bias_theta=0.0, gyro_bias_psi=0.0)
    return params._replace(
        sensors=s,
        delay=DelayParams(0.0),
        actuator=ActuatorParams(tau=0.02),
        model=params.model._replace(tau=0.02, delay=0.0),
    )


# --------------------------------------------------------------------------------------------
# Records made at run time (plugin laws' gains)

_RECORD_TYPES: dict[tuple[str, tuple[str, ...]], type] = {}


def record_type(typename: str, fields: tuple[str, ...]) -> type:
    """The NamedTuple class ``typename(fields)``, one class per (name, fields) in a process, so
    pytrees built from it share their structure (one compile). Its instances pickle by value (the
    class is remade on unpickling), so a Dask worker unpickles a plugin law's gains without the
    plugin's own types."""
    key = (typename, tuple(fields))
    cls = _RECORD_TYPES.get(key)
    if cls is None:
        import collections

        cls = collections.namedtuple(typename, fields)
        cls.__module__ = __name__
        cls.__reduce__ = lambda self: (record, (typename, self._fields, tuple(self)))  # type: ignore[method-assign]
        _RECORD_TYPES[key] = cls
    return cls


def record(typename: str, fields: tuple[str, ...], values: tuple) -> Any:
    """An instance of :func:`record_type` ``(typename, fields)`` holding ``values``."""
    return record_type(typename, fields)(*values)


# --------------------------------------------------------------------------------------------
# Dotted paths


def _child(node: Any, name: str, path: str) -> Any:
    if isinstance(node, tuple) and not hasattr(node, "_fields"):
        if not name.isdigit() or int(name) >= len(node):
            raise KeyError(f"{path}: index {name!r} out of range (0..{len(node) - 1})")
        return node[int(name)]
    fields: tuple[str, ...] = getattr(node, "_fields", ())
    if not hasattr(node, "_fields") or name not in fields:
        allowed = ", ".join(fields)
        raise KeyError(f"{path}: no parameter {name!r} here (allowed: {allowed})")
    return getattr(node, name)


def get_path(tree: Any, path: str) -> Any:
    """Value at a dotted path, e.g. ``get_path(p, "pid.phi.kp")``; KeyError names what exists."""
    node = tree
    for name in path.split("."):
        node = _child(node, name, path)
    return node


def replace_path(tree: Any, path: str, value: Any) -> Any:
    """Copy of ``tree`` with the leaf or subtree at ``path`` replaced by ``value``."""
    head, _, rest = path.partition(".")
    child = _child(tree, head, path)
    new = replace_path(child, rest, value) if rest else value
    if hasattr(tree, "_fields"):
        return tree._replace(**{head: new})
    items = list(tree)
    items[int(head)] = new
    return tuple(items)


def leaf_paths(tree: Any, prefix: str = "") -> list[str]:
    """All dotted paths of float leaves under ``tree``, in pytree order."""
    if hasattr(tree, "_fields"):
        items = [(f, getattr(tree, f)) for f in tree._fields]
    elif isinstance(tree, tuple):
        items = [(str(i), v) for i, v in enumerate(tree)]
    else:
        return [prefix]
    out: list[str] = []
    for name, value in items:
        out += leaf_paths(value, f"{prefix}.{name}" if prefix else name)
    return out


class Interval(NamedTuple):
    """Allowed range of a parameter; ``open_lo`` excludes the lower bound itself."""

    lo: float = -math.inf
    hi: float = math.inf
    open_lo: bool = False
    allow_inf: bool = False

    def contains(self, v: float) -> bool:
        if math.isnan(v) or (math.isinf(v) and not self.allow_inf):
            return False
        return (v > self.lo if self.open_lo else v >= self.lo) and v <= self.hi

    def describe(self) -> str:
        lo = "-inf" if self.lo == -math.inf else f"{self.lo:g}"
        hi = "inf" if self.hi == math.inf else f"{self.hi:g}"
        kind = "a number" if self.allow_inf else "a finite number"
        if self.lo == -math.inf and self.hi == math.inf:
            return kind  # not "a finite number in [-inf, inf)"
        left = "(" if self.open_lo or (self.lo == -math.inf and not self.allow_inf) else "["
        right = "]" if self.allow_inf or self.hi != math.inf else ")"
        return f"{kind} in {left}{lo}, {hi}{right}"


# The shortest growth window [s]: the closed loop opens growth windows at the first tick of its
# blocks of ticks, which are no longer than this (flight/closed_loop.block_len), so that every
# window spans at least one block.
MIN_GROWTH_WINDOW = 0.1

POSITIVE = Interval(0.0, open_lo=True)
NONNEG = Interval(0.0)
FINITE = Interval()

# Patterns match dotted paths; '*' matches one path element. First match wins; default FINITE.
LIMITS: dict[str, Interval] = {
    "plant.g": NONNEG,
    "plant.kt": NONNEG,
    "plant.kr": NONNEG,
    "plant.kt_axial": NONNEG,
    "plant.kr_lin": NONNEG,
    "plant.*": POSITIVE,
    "actuator.tau": POSITIVE,
    "delay.input": NONNEG,
    "sensors.*_rate": POSITIVE,
    "sensors.*_sigma": NONNEG,
    "sensors.noise_scale": NONNEG,
    "sensors.gyro_bias_scale": FINITE,
    "sensors.gyro_bias_*": FINITE,
    "estimator.*": POSITIVE,
    "model.uncertainty": Interval(0.0, 0.99),
    "model.delay": NONNEG,
    "model.g": NONNEG,
    "model.kt": NONNEG,
    "model.*": POSITIVE,
    "mfsmc.sigma": NONNEG,
    "smc.sigma": NONNEG,
    "mfsmc.*": POSITIVE,
    "smc.*": POSITIVE,
    "hosm.alpha_*": Interval(0.0, 1.0, open_lo=True),
    "hosm.*": POSITIVE,
    "pid.*.tau_d": POSITIVE,
    "pid.*.rate_weight": Interval(0.0, 1.0),
    "pid.*.measured_rate": Interval(0.0, 1.0),
    "pid.*.*": NONNEG,
    "trajectory.*.*.*.duration": POSITIVE,
    "trajectory.*.*.*.blend": POSITIVE,
    "trajectory.*.*.*.fade": POSITIVE,
    "trajectory.*.*.*.freq": NONNEG,
    "metrics.eval_end": Interval(0.0, allow_inf=True),
    "metrics.eval_start": NONNEG,
    "metrics.growth_span": Interval(0.0, 1.0, open_lo=True),
    "metrics.growth_window": Interval(MIN_GROWTH_WINDOW),
    "metrics.*": POSITIVE,
}


def _match(pattern: str, path: str) -> bool:
    import fnmatch

    p, q = pattern.split("."), path.split(".")
    return len(p) == len(q) and all(fnmatch.fnmatchcase(b, a) for a, b in zip(p, q))


# Plugin laws' gain limits, ``laws.<law>.<pattern>`` -> Interval (filled as plugins load).
LAW_LIMITS: dict[str, Interval] = {}


def limits_for(path: str) -> Interval:
    """Allowed range of the parameter at ``path`` (see :data:`LIMITS`; a plugin law's gains:
    :data:`LAW_LIMITS`, default any finite number)."""
    if path.startswith("laws."):
        return next((v for k, v in LAW_LIMITS.items() if _match(k, path)), FINITE)
    for pattern, interval in LIMITS.items():
        if _match(pattern, path):
            return interval
    return FINITE
