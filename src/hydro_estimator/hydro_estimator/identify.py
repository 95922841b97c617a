"""Online identification: an unscented Kalman filter with the model's parameters as states.

What the thesis leaves for future work (6.3): estimate the leakage coefficients, the
friction and the bulk modulus during ordinary operation with the Kalman filter, as
auxiliary states, instead of separate test procedures. This is *joint* estimation: the
state ``[x, x_dot, p_A, p_B]`` of (4.5)/(4.45) is augmented with the logarithms of the
identified parameters relative to their starting values,

.. math:: \\theta_j = \\ln(\\pi_j / \\pi_{j,0}),

which follow a random walk, ``theta_{k+1} = theta_k + w_k``, ``w_k ~ N(0, q_theta)``.
The log keeps every sigma point's parameter positive whatever the spread, and makes the
random walk relative. ``q_theta`` is small once the estimates have settled (long memory:
accuracy), boosted for the first seconds (what the filter concluded from its prior and a
settling state is forgotten), and a change detector on the innovations re-inflates the
leakage coefficients' covariance when a parameter changes (a worn pump), instead of a
large random walk throughout (:class:`IdentifierConfig`). Identified parameters:

* pump drive: ``c_i`` (C_i), ``c_e`` (C_ea = C_eb, the two pumps' external leakage
  taken equal as 5.1.1 does: at the pressures of one pressure sum the two are nearly
  collinear in the flow balances), ``b`` and ``bulk_modulus`` (E);
* valve drive: ``b``, ``bulk_modulus`` and ``k_v`` (K_v of (3.66)).

The process model is :mod:`hydro_plant.model`'s (one physics): pump flows (3.15)-(3.17)
into the moving chamber volumes (3.18)-(3.19) and the load (3.23); the orifices (3.66)
for the valve drive fed by the supply line, whose pressure ``p_s`` is a fifth state
(``supply_dynamic``; held at ``supply_pressure`` without it) — with each sigma point's
own parameters, integrated by classical RK4 (``substeps`` per sample, as
:mod:`hydro_estimator.ukf`), the inputs held over the sample (pump speeds [rev/s] or
the spool command [V]). Sigma points: filterpy's Julier points with kappa = 0 (4.98)-
(4.99), the compiled transform of :mod:`hydro_estimator.ukf`. The measurement model is
the plain filters' ``z = [x, p_A, p_B]`` with the pressures' mean reading of a
rounding transducer (:func:`expected_reading`); R adds the quantisation variance
``q^2 / 12`` to the noise variance (a 0.4 MPa step is coarse, section 3.1).

Plain Python/numpy (no ROS): :func:`identify_records` runs it over a recorded or
simulated run after the fact; the estimator node runs the same class online.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.kalman import UnscentedKalmanFilter
from numba import njit
from numpy.typing import NDArray

from hydro_estimator.common import PUMP_Q, VALVE_Q, Estimate, FilterHealth, repair_covariance
from hydro_estimator.compiled import pack_coefficients, propagate_with_parameters
from hydro_estimator.ukf import BatchJulierSigmaPoints, unscented_transform
from hydro_msgs_py.units import M3_PER_MM3, MM_PER_M, MPA_PER_PA, PA_PER_MPA
from hydro_plant.changes import ParameterChange, params_at
from hydro_plant.errors import ParameterError
from hydro_plant.model import N_STATES, PUMP, make_workspace, model_coefficients
from hydro_plant.params import RigParams

__all__ = ["PARAMETERS", "UNITS", "SI", "IdentifierConfig", "ParameterIdentifier",
           "IdentificationRecord", "identify_records", "parameter_values", "expected_reading",
           "starting_params", "truth_history"]

Array = NDArray[np.float64]
DIM_STATE = 4
MEASURED = np.array([0, 2, 3])
PARAMETERS = {"pump": ("c_i", "c_e", "b", "bulk_modulus"),
              "valve": ("b", "bulk_modulus", "k_v")}
UNITS = {"c_i": "mm^3/(s MPa)", "c_e": "mm^3/(s MPa)", "b": "N s/mm", "bulk_modulus": "MPa",
         "k_v": "mm^3/(s V sqrt(MPa))"}
# thesis unit -> SI (REP 103, what /hydro/identified carries), and the SI names
SI = {"c_i": ("c_i_m3_per_s_Pa", M3_PER_MM3 * MPA_PER_PA),
      "c_e": ("c_e_m3_per_s_Pa", M3_PER_MM3 * MPA_PER_PA),
      "b": ("b_N_s_per_m", MM_PER_M), "bulk_modulus": ("bulk_modulus_Pa", PA_PER_MPA),
      "k_v": ("k_v_m3_per_s_V_sqrtPa", M3_PER_MM3 / math.sqrt(PA_PER_MPA))}
# parameter -> ModelCoefficients fields it sets
_FIELDS = {"c_i": ("c_i",), "c_e": ("c_ea", "c_eb"), "b": ("viscous",),
           "bulk_modulus": ("bulk",), "k_v": ("kv",)}


def parameter_values(params: RigParams, mode: str) -> dict[str, float]:
    """The identified parameters' values in ``params`` (thesis units, see ``UNITS``).

    ``c_e`` is the mean of ``C_ea`` and ``C_eb``.
    """
    if mode not in PARAMETERS:
        raise ParameterError(f"mode = {mode!r} is not allowed (allowed: pump, valve)")
    pc, vc = params.pump_circuit, params.valve_circuit
    every = {"c_i": pc.internal_leakage_mm3_per_s_MPa,
             "c_e": 0.5 * (pc.external_leakage_a_mm3_per_s_MPa
                           + pc.external_leakage_b_mm3_per_s_MPa),
             "b": params.load.viscous_friction_N_s_per_mm,
             "bulk_modulus": params.oil.bulk_modulus_MPa,
             "k_v": vc.flow_gain_mm3_per_s_V_sqrtMPa}
    return {k: float(every[k]) for k in PARAMETERS[mode]}


def truth_history(params: RigParams, mode: str, changes: tuple[ParameterChange, ...],
                  t: Array) -> Array:
    """The identified parameters' true values at each time of ``t`` on a rig that changes.

    Parameters
    ----------
    params
        The rig at the start of the run.
    mode
        ``"pump"`` or ``"valve"``.
    changes
        The rig's changes during the run (:mod:`hydro_plant.changes`).
    t : (N,) array
        Times from the run's start [s].

    Returns
    -------
    (N, m) ndarray
        :func:`parameter_values` at each time (thesis units, ``UNITS``).
    """
    t = np.asarray(t, dtype=float)
    out = np.tile(list(parameter_values(params, mode).values()), (t.size, 1))
    for time in sorted({c.time for c in changes}):
        # from the sample the plant switches at (ParameterChange.step), within rounding
        out[t >= time - 1e-9 * max(1.0, time)] = list(
            parameter_values(params_at(params, changes, time), mode).values())
    return out


RANDOM_WALK = {"pump": 3e-5, "valve": 1e-4}  # default random_walk_std (IdentifierConfig)
# default q_state (IdentifierConfig): the plain filters' (4.115) / (4.117), but the pump
# drive's position noise a hundredth of (4.115)'s. x' = x_dot is kinematics, not a model
# with errors; (4.115)'s 2.36e-5 mm^2 per sample is a white velocity of 5 mm/s, which
# hides the creep of the held piston (0.015 mm/s for 5 % of C_e) that tells C_e from C_i
Q_STATE = {"pump": (PUMP_Q[0] * 1e-2, *PUMP_Q[1:]), "valve": VALVE_Q}
_FAST = ("c_i", "c_e")  # what a detected change re-inflates to reset_std (IdentifierConfig)

_KEYS = {"c_i": (("pump_circuit", "internal_leakage_mm3_per_s_MPa"),),
         "c_e": (("pump_circuit", "external_leakage_a_mm3_per_s_MPa"),
                 ("pump_circuit", "external_leakage_b_mm3_per_s_MPa")),
         "b": (("load", "viscous_friction_N_s_per_mm"),),
         "bulk_modulus": (("oil", "bulk_modulus_MPa"),),
         "k_v": (("valve_circuit", "flow_gain_mm3_per_s_V_sqrtMPa"),)}


def starting_params(params: RigParams, mode: str) -> RigParams:
    """``params`` with the identified parameters at the thesis' values (the defaults).

    What an identification starts from on a rig whose leakage, friction, bulk modulus
    (and valve gain) are not known: the data-sheet / thesis values (Table 3-7, 5.1).
    """
    defaults = parameter_values(RigParams(), mode)
    values: dict[str, dict[str, float]] = {}
    for name in PARAMETERS[mode]:
        base = getattr(RigParams(), _KEYS[name][0][0])
        for section, key in _KEYS[name]:
            values.setdefault(section, {})[key] = (getattr(base, key) if name != "c_e"
                                                   else defaults["c_e"])
    return params.with_values(values)


@dataclass(frozen=True)
class IdentifierConfig:
    """Tuning of the identifier.

    Attributes
    ----------
    initial_std : float
        Prior standard deviation of each ``theta_j`` [-] (0.3: a factor e^0.3 = 1.35
        either way; the rigs it is checked on are within +-30 % of the thesis' values).
    random_walk_std : float, optional
        Standard deviation of the random walk of each ``theta_j`` per sample [-] once
        the estimates have settled (``sqrt(q_theta)``). Default per drive
        (``RANDOM_WALK``): pump 3e-5 per 1 ms sample (about 0.1 % in one second of no
        information); valve 1e-4 — the valve filter holds the supply pressure constant
        where the rig's moves, its innovations are larger than it expects (the detector's
        statistic at a median of 15-25 instead of 3), and with 3e-5 the covariance of E
        and K_v collapsed to 0.15-0.3 % while they were 1 % off.
    boost_std : float
        The random walk's standard deviation per sample right after the start and after
        a detected change [-]; it decays to ``random_walk_std`` with ``boost_time_s``:
        ``q_theta(t) = random_walk_std^2 + boost_std^2 exp(-(t - t_0) / boost_time_s)``.
        What the filter learned in the first seconds, from a prior far from the truth
        and a state estimate still settling, is forgotten at that pace instead of being
        locked in by a collapsed covariance (0: no boost).
    boost_time_s : float
        Its decay time constant [s].
    detector_window_s : float
        Change detector: time constant [s] of the exponentially weighted mean ``m`` of
        the whitened innovations ``S^{-1/2} (z - h)``. With the right parameters they are
        zero-mean, ``|m|^2 (1 + lambda) / (1 - lambda)`` about chi-square with 3 degrees
        of freedom (``lambda = exp(-dt / window)``); a parameter that changed makes the
        innovations biased and the statistic grow.
    detector_threshold : float
        The statistic above which a change is declared [-] (0: no detector; the
        detector watches the pump drive only, whose leakage coefficients wear fast). On a
        change the parameters' covariance is re-inflated to ``reset_std`` (their
        correlations with the state and each other dropped) and the boost restarts,
        so that the filter re-learns them from the data after the change instead of
        moving the best-observed mix of them.
    reset_std : float
        Standard deviation of each leakage coefficient's ``theta_j`` (``c_i``, ``c_e``:
        what wears fast, a damaged seal) after a detected change [-].
    reset_std_slow : float
        The same for the others (``b``, ``bulk_modulus``, ``k_v``: oil, load and valve
        properties that change slowly, with temperature or air content) [-]. Measured:
        re-inflating all four pump parameters alike after C_i doubled moved C_i to the
        new truth in 0.03 s, but E to +225 % and C_e to -78 % with it, a combination the
        innovations could not tell from the truth over the following 15 s (with
        this reset E still ends +12 % and C_e -71 % 15 s after the change).
    holdoff_s : float
        Time after the start and after a detected change during which the detector
        does not fire [s] (the re-learning transient has biased innovations itself).
    q_state : tuple of 4 floats, optional
        Diagonal of the state part of Q [mm^2, (mm/s)^2, MPa^2, MPa^2]; default
        ``Q_STATE``: the plain filters' (4.115) (pump) / (4.117) (valve), so that the
        state estimate is theirs once the parameters are, but the pump drive's position
        entry a hundredth of (4.115)'s: ``x' = x_dot`` is exact, and the larger noise
        hides the creep of the held piston that tells C_e from C_i
        (docs/experiments.md, Tuning).
    dt : float
        Sample time [s].
    substeps : int
        RK4 sub-steps per sample of the process model.
    supply_pressure : float
        Valve drive: the model's supply pressure [MPa] (with ``supply_dynamic`` the
        supply pressure state's starting value).
    supply_dynamic : bool
        Valve drive: the supply pressure ``p_s`` a state of the filter (not measured),
        integrated with the model's supply (:func:`hydro_plant.model.supply_flows`: the
        two pumps, the relief valve and the line volume of the rig's parameters), instead
        of held at ``supply_pressure``: the rig's supply sags while the piston moves, and
        held constant that misfit shows as slowly varying innovations that make the filter
        overconfident (docs/experiments.md, Tuning). False: ``dim_state`` 4.
    supply_q : float
        Its process noise [MPa^2 per sample] (the pressures' of (4.117)).
    """

    initial_std: float = 0.3
    random_walk_std: float | None = None
    boost_std: float = 1e-3
    boost_time_s: float = 10.0
    detector_window_s: float = 0.5
    detector_threshold: float = 40.0
    reset_std: float = 0.3
    reset_std_slow: float = 0.03
    holdoff_s: float = 5.0
    q_state: tuple[float, ...] | None = None
    dt: float = 1e-3
    substeps: int = 4
    supply_pressure: float = 8.3
    supply_dynamic: bool = True
    supply_q: float = 5.77e-12

    def __post_init__(self) -> None:
        if self.random_walk_std is not None and not (
                isinstance(self.random_walk_std, (int, float))
                and math.isfinite(self.random_walk_std) and self.random_walk_std > 0):
            raise ParameterError(f"identify random_walk_std = {self.random_walk_std!r} is out "
                                 f"of range (allowed: > 0)")
        for name in ("initial_std", "boost_time_s", "detector_window_s",
                     "reset_std", "reset_std_slow", "dt", "supply_pressure", "supply_q"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"identify {name} = {value!r} is out of range "
                                     f"(allowed: > 0)")
        for name in ("boost_std", "detector_threshold", "holdoff_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ParameterError(f"identify {name} = {value!r} is out of range "
                                     f"(allowed: >= 0)")
        if self.q_state is not None:
            q = np.asarray(self.q_state, dtype=float)
            if q.shape != (DIM_STATE,) or not np.all(np.isfinite(q)) or np.any(q <= 0):
                raise ParameterError(f"identify q_state = {list(self.q_state)!r} is not allowed "
                                     f"(allowed: 4 positive finite numbers)")
        if not isinstance(self.supply_dynamic, bool):
            raise ParameterError(f"identify supply_dynamic = {self.supply_dynamic!r} is not "
                                 f"allowed (allowed: true, false)")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 100):
            raise ParameterError(f"identify substeps = {self.substeps!r} is out of range "
                                 f"(allowed: integer 1 to 100)")


class ParameterIdentifier(UnscentedKalmanFilter):
    """The augmented-state UKF of one drive (see the module docstring).

    Parameters
    ----------
    params
        Rig parameters: the model, the sensors (R), and the starting values of the
        identified parameters.
    mode
        ``"pump"`` or ``"valve"``.
    config
        Tuning.

    Attributes
    ----------
    x : (dim_state + m,) ndarray
        ``[x mm, x_dot mm/s, p_A MPa, p_B MPa, theta_1 .. theta_m]``; the valve drive
        with ``supply_dynamic``: ``[.., p_B, p_s MPa, theta_1 ..]``.
    P : (dim_state + m, dim_state + m) ndarray
        Its covariance.
    dim_state : int
        The physical states ahead of the parameters (4, or 5 with the supply pressure).
    names : tuple of str
        The identified parameters (``PARAMETERS[mode]``).
    initial : (m,) ndarray
        Their starting values (thesis units).
    health : FilterHealth
    """

    def __init__(self, params: RigParams, mode: str, config: IdentifierConfig | None = None
                 ) -> None:
        config = config or IdentifierConfig()
        self.names = PARAMETERS.get(mode, ())
        self.initial = np.array(list(parameter_values(params, mode).values()))
        m = len(self.names)
        dynamic = mode == "valve" and config.supply_dynamic
        self.dim_state = DIM_STATE + 1 if dynamic else DIM_STATE  # + p_s: the valve's supply
        n = self.dim_state + m
        s = params.sensors
        self.resolution = s.pressure_resolution_MPa
        self.noise_std = (math.sqrt(s.pressure_a_noise_variance_MPa2),
                          math.sqrt(s.pressure_b_noise_variance_MPa2))
        super().__init__(dim_x=n, dim_z=3, dt=config.dt,
                         hx=self._hx if self.resolution > 0 else _hx, fx=_unused_fx,
                         points=BatchJulierSigmaPoints(n, kappa=0.0))
        self.mode, self.config = mode, config
        coeffs = model_coefficients(params, mode, supply_dynamic=dynamic, ideal_actuators=True)
        if mode == "valve":
            coeffs = coeffs._replace(supply_pressure=config.supply_pressure)
        self.coeffs = coeffs
        self.gamma = params.cylinder.gamma
        quantum = s.pressure_resolution_MPa ** 2 / 12.0
        self.R = np.diag([max(s.position_noise_variance_mm2
                              + s.position_resolution_mm ** 2 / 12.0, 1e-12),
                          max(s.pressure_a_noise_variance_MPa2 + quantum, 1e-12),
                          max(s.pressure_b_noise_variance_MPa2 + quantum, 1e-12)])
        q_state = config.q_state or Q_STATE.get(mode, VALVE_Q)
        self.random_walk_std = config.random_walk_std or RANDOM_WALK[mode]
        extra_q = [config.supply_q] if dynamic else []
        extra_p = [self.R[1, 1]] if dynamic else []
        self.Q = np.diag([*q_state, *extra_q,
                          *[self.random_walk_std ** 2 + config.boost_std ** 2] * m])
        self.P0 = np.diag([self.R[0, 0], 100.0, self.R[1, 1], self.R[2, 2], *extra_p,
                           *[config.initial_std ** 2] * m])
        self.P = self.P0.copy()
        self.health = FilterHealth()
        self.initialised = False
        self.changes_detected: list[float] = []
        self.detector_statistic = 0.0
        self._k = 0  # samples since the start
        self._k_event = 0  # sample of the start or of the last detected change
        self._lambda = math.exp(-config.dt / config.detector_window_s)
        self._m = np.zeros(3)
        fields = type(self.coeffs)._fields
        # only a drive with a parameter that wears fast (the pump's leakage) watches for
        # changes: b, E, K_v have nothing to re-learn fast (and the valve filter's
        # statistic, with the supply pressure held constant, sat at a median of 15-23,
        # peaks 138, with the right parameters; with p_s a state 1.8-2.0, peaks 25)
        self._detecting = config.detector_threshold > 0 and any(n in _FAST for n in self.names)
        self._reset_variance = np.array([
            (config.reset_std if name in _FAST else config.reset_std_slow) ** 2
            for name in self.names])
        self._packed = pack_coefficients(self.coeffs)
        # where each parameter goes in the packed coefficients (-1: no more slots)
        self._slots = np.full((m, max((len(_FIELDS[n]) for n in self.names), default=1)), -1,
                              dtype=np.int64)
        for j, name in enumerate(self.names):
            self._slots[j, :len(_FIELDS[name])] = [fields.index(f) for f in _FIELDS[name]]
        self._one = np.zeros((1, N_STATES))
        self._work = make_workspace(1)
        self._U = np.zeros(2)
        # compile (or load from numba's cache) f[] now, not at the first sample
        points = np.zeros((self._num_sigmas, n))
        propagate_with_parameters(points, self._U, self._packed, self.initial,
                                  self._slots, self.dim_state, config.dt, config.substeps,
                                  self._one.copy(), self._work, points.copy())

    # ------------------------------------------------------------------ model
    def compute_process_sigmas(self, dt: float, fx: Any = None, **fx_args: Any) -> None:
        """Each sigma point through f[] with its own parameters (RK4 of the model), in
        one compiled call (:func:`hydro_estimator.compiled.propagate_with_parameters`)."""
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        u = fx_args.get("u")
        row = self._one
        if self.coeffs.circuit == PUMP:
            self._U[0], self._U[1] = float(u[0]), float(u[1])  # type: ignore[index]
            row[0, 4] = 0.0
            row[0, 5:] = self._U
        else:
            self._U[0] = float(u)  # type: ignore[arg-type]
            self._U[1] = self.coeffs.supply_speed if self.coeffs.supply_dynamic else 0.0
            row[0, 4] = self.coeffs.supply_pressure  # the sigma point's p_s when a state
            row[0, 5:] = (self._U[0], 0.0)
        propagate_with_parameters(sigmas, self._U, self._packed, self.initial, self._slots,
                                  self.dim_state, dt, self.config.substeps, row, self._work,
                                  self.sigmas_f)

    def _hx(self, x: Array) -> Array:
        """h[]: position and the mean readings of the rounding pressure transducers."""
        return np.array([x[0], _expected_one(x[2], self.resolution, self.noise_std[0], 8),
                         _expected_one(x[3], self.resolution, self.noise_std[1], 8)])

    def cross_variance(self, x: Array, z: Array, sigmas_f: Array, sigmas_h: Array) -> Array:
        """P_xz of (4.106) as one product."""
        return ((sigmas_f - x).T * self.Wc) @ (sigmas_h - z)

    # ------------------------------------------------------------------ step
    def initialise(self, z: Array) -> None:
        """Start at the measurement ``z = [x, p_A, p_B]`` at rest, parameters at their
        starting values."""
        self.x = np.zeros(self._dim_x)
        self.x[:DIM_STATE] = [z[0], 0.0, z[1], z[2]]
        if self.dim_state > DIM_STATE:
            self.x[DIM_STATE] = self.coeffs.supply_pressure
        self.P = self.P0.copy()
        self.initialised = True
        self._k = self._k_event = 0
        self._m[:] = 0.0

    def step(self, z: Array, u: Any) -> Estimate:
        """One sample: predict with the last sample's command, update with ``z``.

        Parameters
        ----------
        z : (3,) array
            ``[x mm, p_A MPa, p_B MPa]``; NaN channels are not used.
        u
            Pump speeds ``[n1, n2]`` [rev/s] or the spool command [V] held over the
            last sample.
        """
        health = self.health
        health.steps += 1
        if not self.initialised:
            if not np.all(np.isfinite(z)):
                health.skipped_updates += 1
                return Estimate(x=math.nan, v=math.nan, p_a=math.nan, p_b=math.nan,
                                p_load=math.nan)
            self.initialise(z)
            return self.estimate()
        self._k += 1
        self._random_walk()
        try:
            self.predict(UT=unscented_transform, u=u)
        except np.linalg.LinAlgError:
            self._repair()
            self.predict(UT=unscented_transform, u=u)
        valid = np.isfinite(z)
        if valid.all():
            self.update(z, UT=unscented_transform)
            self._detect()
        elif valid.any():
            health.partial_updates += 1
            rows = MEASURED[valid]
            self.update(z[valid], R=self.R[np.ix_(valid, valid)], UT=unscented_transform,
                        hx=lambda x: x[rows])
        else:
            health.skipped_updates += 1
        if not np.all(np.isfinite(self.P)):
            self._repair()
        return self.estimate()

    def _random_walk(self) -> None:
        """Q of the parameters for this sample: the base random walk plus the boost that
        decays from the start or the last detected change (``IdentifierConfig``)."""
        c = self.config
        since = (self._k - self._k_event) * c.dt
        q = self.random_walk_std ** 2 + c.boost_std ** 2 * math.exp(-since / c.boost_time_s)
        idx = np.arange(self.dim_state, self._dim_x)
        self.Q[idx, idx] = q

    def _detect(self) -> None:
        """The change detector on this sample's innovation (``IdentifierConfig``).

        ``m_k = lambda m_{k-1} + (1 - lambda) S^{-1/2} y_k``; a change is declared when
        ``|m|^2 (1 + lambda) / (1 - lambda)`` exceeds the threshold outside the hold-off:
        the parameters' covariance is then re-inflated (``reset_std``, uncorrelated).
        """
        c = self.config
        lam = self._lambda
        try:
            white = np.linalg.solve(np.linalg.cholesky(self.S), self.y)
        except np.linalg.LinAlgError:
            return
        self._m = lam * self._m + (1.0 - lam) * white
        self.detector_statistic = float(self._m @ self._m) * (1.0 + lam) / (1.0 - lam)
        if (not self._detecting or self.detector_statistic <= c.detector_threshold
                or (self._k - self._k_event) * c.dt < c.holdoff_s):
            return
        n = self.dim_state
        variance = np.maximum(np.diag(self.P)[n:], self._reset_variance)
        self.P[n:, :] = 0.0
        self.P[:, n:] = 0.0
        self.P[n:, n:] = np.diag(variance)
        self._k_event = self._k
        self._m[:] = 0.0
        self.changes_detected.append(self._k * c.dt)
        self.health.note(f"parameter change detected at step {self.health.steps}")

    def _repair(self) -> None:
        P, what = repair_covariance(self.P, self.P0)
        self.P = P
        if what == "reset":
            self.health.covariance_resets += 1
        elif what:
            self.health.covariance_repairs += 1
        if what:
            self.health.note(f"covariance {what} at step {self.health.steps}")

    def estimate(self) -> Estimate:
        """The state estimate (as the plain filters give it)."""
        x = self.x
        return Estimate(x=x[0], v=x[1], p_a=x[2], p_b=x[3], p_load=self.gamma * x[2] - x[3])

    @property
    def parameters(self) -> dict[str, float]:
        """The current estimates of the parameters (thesis units, ``UNITS``)."""
        values = self.initial * np.exp(self.x[self.dim_state:])
        return dict(zip(self.names, values.tolist(), strict=True))

    @property
    def parameter_std(self) -> dict[str, float]:
        """Their standard deviations (thesis units): ``value * sigma_theta``, the first
        order of ``exp``."""
        sigma = np.sqrt(np.maximum(np.diag(self.P)[self.dim_state:], 0.0))
        values = self.initial * np.exp(self.x[self.dim_state:])
        return dict(zip(self.names, (values * sigma).tolist(), strict=True))


def expected_reading(value: Array | float, resolution: float, noise_std: float,
                     *, terms: int = 8) -> Array:
    """The mean reading of a transducer that adds noise, then rounds to its resolution.

    For ``y = q round((p + n) / q)``, ``n ~ N(0, sigma^2)``, the rounding error's
    Fourier series ``q round(y/q) - y = -(q/pi) sum_k (-1)^(k+1) sin(2 pi k y/q) / k``
    averaged over the noise (``E sin(a (p + n)) = sin(a p) exp(-a^2 sigma^2 / 2)``) gives

    .. math:: E[y] = p - \\frac{q}{\\pi} \\sum_{k \\ge 1} \\frac{(-1)^{k+1}}{k}
              e^{-2 \\pi^2 k^2 \\sigma^2 / q^2} \\sin(2 \\pi k p / q)

    a smoothed staircase, strictly increasing for ``sigma > 0``. With it as h[], the
    filter expects what the transducer reads on average, so the 0.4 MPa steps (with a
    noise of only 0.08 MPa they hardly average out, section 3.1) do not bias the
    pressures, and the leakage identified from them.

    Parameters
    ----------
    value : float or ndarray
        True value (e.g. pressure [MPa]).
    resolution : float
        Step ``q`` (0: no rounding, the value itself).
    noise_std : float
        ``sigma`` of the noise added before the rounding (same unit).
    terms : int
        Harmonics summed (the 8th is below 1e-6 q for sigma/q >= 0.1).
    """
    p = np.asarray(value, dtype=float)
    if resolution <= 0:
        return p
    k = np.arange(1, terms + 1)
    weights = (-1.0) ** (k + 1) / k * np.exp(-2.0 * (math.pi * k * noise_std / resolution) ** 2)
    phase = 2.0 * math.pi * np.multiply.outer(p, k) / resolution
    return np.asarray(p - resolution / math.pi * (np.sin(phase) @ weights))


@njit(cache=True)
def _expected_one(p: float, resolution: float, noise_std: float, terms: int) -> float:
    """:func:`expected_reading` of one value (compiled: h[] runs it for every sigma point)."""
    out = p
    for k in range(1, terms + 1):
        weight = (1.0 if k % 2 == 1 else -1.0) / k * math.exp(
            -2.0 * (math.pi * k * noise_std / resolution) ** 2)
        out -= resolution / math.pi * weight * math.sin(2.0 * math.pi * k * p / resolution)
    return out


def _hx(x: Array) -> Array:
    """h[] without transducer rounding: position and both chamber pressures."""
    return x[MEASURED]


def _unused_fx(x: Array, dt: float, **_: Any) -> Array:  # pragma: no cover
    raise NotImplementedError("ParameterIdentifier propagates its sigma points itself")


@dataclass(frozen=True)
class IdentificationRecord:
    """The identifier's history over a run.

    Attributes
    ----------
    t : (N,) ndarray
        Sample times [s].
    names : tuple of str
        The identified parameters.
    values, std : (N, m) ndarray
        Estimates and standard deviations per sample (thesis units, ``UNITS``).
    state : (N, 4) ndarray
        The state estimate ``[x mm, x_dot mm/s, p_A MPa, p_B MPa]``.
    health : FilterHealth
    detected : tuple of float
        Times [s] the change detector declared a change (``IdentifierConfig``).
    """

    t: Array
    names: tuple[str, ...]
    values: Array
    std: Array
    state: Array
    health: FilterHealth
    detected: tuple[float, ...] = ()

    def final(self) -> dict[str, tuple[float, float]]:
        """``{name: (value, std)}`` at the last sample."""
        return {n: (float(self.values[-1, j]), float(self.std[-1, j]))
                for j, n in enumerate(self.names)}


def identify_records(z: Array, u: Array, params: RigParams, mode: str, *,
                     config: IdentifierConfig | None = None, dt: float = 1e-3
                     ) -> IdentificationRecord:
    """Run the identifier over a run's measurements and commands, after the fact.

    Parameters
    ----------
    z : (N, 3) array
        Measured ``[x mm, p_A MPa, p_B MPa]`` per sample.
    u : (N, 2) or (N,) array
        The command of each sample [rev/s] (pump: ``n1, n2``) or [V] (valve); sample k
        is predicted with ``u[k-1]``, as the estimator node does.
    params, mode, config
        As :class:`ParameterIdentifier`.
    dt
        Sample time [s].
    """
    z = np.asarray(z, dtype=float)
    u = np.asarray(u, dtype=float)
    if z.ndim != 2 or z.shape[1] != 3 or u.shape[0] != z.shape[0]:
        raise ParameterError(f"z of shape {z.shape} and u of shape {u.shape} do not fit "
                             f"(allowed: (N, 3) and (N, ...))")
    ident = ParameterIdentifier(params, mode, config)
    n, m = z.shape[0], len(ident.names)
    values, std, state = np.empty((n, m)), np.empty((n, m)), np.empty((n, DIM_STATE))
    u_prev: Any = np.zeros(2) if mode == "pump" else 0.0
    for k in range(n):
        ident.step(z[k], u_prev)
        values[k] = list(ident.parameters.values())
        std[k] = list(ident.parameter_std.values())
        state[k] = ident.x[:DIM_STATE]
        u_prev = u[k]
    return IdentificationRecord(t=np.arange(n) * dt, names=ident.names, values=values, std=std,
                                state=state, health=ident.health,
                                detected=tuple(ident.changes_detected))
