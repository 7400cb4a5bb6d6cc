"""Driver models at the driver rate (100 Hz): speed control, path following, open-loop programs.

* Speed: a PI law on the speed error, scaled by mass and wheel radius so the same gains suit a
  300 kg race car and a 3 t van, plus the level-road load at the target speed:
  ``T = r (0.5 rho C_d A v_t^2 + f_r m g) + m r (kp e + ki int e)``, split into drive (T > 0) and
  brake torque (T < 0), with anti-windup by clamping the integral while the torque saturates. The
  target comes from a speed profile along the path: the manoeuvre's cap, the curvature limit
  ``v <= sqrt(a_y,max / |k|)`` and forward/backward passes with the acceleration and braking limits.
* Steering: a preview controller (:class:`PreviewSteering`): path-curvature feedforward plus a
  pure-pursuit correction from the error at a speed-dependent look-ahead ``L_d = L_min + T_p v``,
  road-wheel angle ``delta = atan(L k) + K_us v^2 k`` (kinematic angle plus the linear understeer
  of the car), times the steering ratio for the steering wheel; then the human: a reaction delay
  (FIFO at the driver rate) and a steering-rate limit.
* Open-loop steering programs (a steering robot, no delay): NHTSA fishhook and FMVSS 126 sine
  with dwell, as tables of (time, steering-wheel angle).
* Throttle modulation on wheel spin (:class:`TractionLimiter`) in every closed-loop driver.
* Emergency braking: the full pedal on a car with ABS; without, a slip limiter (:class:`SlipLimiter`): the brake torque is regulated on
  the worst wheel's slip ratio towards -0.1 and released by a factor when a wheel's slip falls
  below -0.15 (or its circumferential speed collapses). The car has one brake line (fixed front
  bias), so the limiter acts on the total torque.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from scenarios.courses import RoadPath
from suspension_sim.chassis_control import understeer_gradient_rad_per_m_per_s2
from suspension_sim.control import SpeedController
from suspension_sim.simulator import T_DEFL, T_FZ, T_KAPPA, T_OMEGA, T_VX, Controls
from suspension_sim.tire import mf_mu_y, params_array
from suspension_sim.vehicle import GRAVITY_M_PER_S2, Vehicle

DRIVER_DT_S = 0.01  # the driver runs every 10 physics steps
STOP_DECEL_M_PER_S2 = 2.0  # approach to a stop line
PULL_AWAY_M_PER_S2 = 1.5  # target-speed ramp after a stop
HOLD_BRAKE_SHARE = 0.3  # of the maximum brake torque, to hold the car at rest
PANIC_BRAKE_RISE_S = 0.2  # pedal and pressure build-up of a panic stop, zero to full brake torque (chosen, not sourced)


@dataclass(frozen=True)
class VehicleState:
    """What the driver perceives at one update (world frame; ``tires`` is the simulator's truth
    table, rows fl, fr, rl, rr, columns ``TIRE_COLUMNS``)."""

    t_s: float
    x_m: float  # sprung-mass centre of gravity
    y_m: float
    yaw_rad: float
    speed_m_per_s: float
    yaw_rate_rad_per_s: float
    tires: np.ndarray


@dataclass(frozen=True)
class DriverParams:
    """A human driver's gains; ``sample`` draws a plausible individual."""

    preview_time_s: float = 0.9
    min_lookahead_m: float = 4.0
    reaction_delay_s: float = 0.15
    max_steering_rate_rad_per_s: float = 10.0  # at the steering wheel (~570 deg/s)
    speed_kp_per_s: float = 1.5
    speed_ki_per_s2: float = 0.3
    speed_preview_s: float = 0.6  # the speed target is read this far ahead on the profile
    prediction_time_s: float = 0.25  # how far ahead the driver predicts the car's pose
    lane_offset_m: float = 0.0  # where the driver holds the car relative to the path (+ left)

    def __post_init__(self) -> None:
        for name in ("preview_time_s", "min_lookahead_m", "max_steering_rate_rad_per_s", "speed_kp_per_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("reaction_delay_s", "speed_ki_per_s2", "speed_preview_s", "prediction_time_s"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")

    def sample(self, rng: np.random.Generator, spread: float = 0.15) -> DriverParams:
        """These gains, each scaled by an independent uniform factor in [1 - spread, 1 + spread]."""
        f = rng.uniform(1.0 - spread, 1.0 + spread, size=6)
        return replace(self, preview_time_s=self.preview_time_s * f[0], min_lookahead_m=self.min_lookahead_m * f[1],
                       reaction_delay_s=self.reaction_delay_s * f[2],
                       max_steering_rate_rad_per_s=self.max_steering_rate_rad_per_s * f[3],
                       speed_kp_per_s=self.speed_kp_per_s * f[4], speed_ki_per_s2=self.speed_ki_per_s2 * f[5])

    def to_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


# --- vehicle characteristics the driver knows -------------------------------------------------


def lateral_limit_m_per_s2(vehicle: Vehicle) -> float:
    """The car's lateral capability: the lower of the tires' peak lateral friction at the static
    loads and the static stability factor ``track / (2 h_cg)``, times g."""
    mu = min(mf_mu_y(params_array(a.tire), 0.5 * load) for a, load in zip((vehicle.front, vehicle.rear),
                                                                              vehicle.static_axle_loads_N()))
    track = 0.5 * (vehicle.front.track_m + vehicle.rear.track_m)
    return GRAVITY_M_PER_S2 * min(mu, track / (2.0 * vehicle.chassis.cg_height_m))


def road_wheel_angle_rad(vehicle: Vehicle, curvature_per_m: float, speed_m_per_s: float) -> float:
    """Steady-state road-wheel angle for a path curvature: ``atan(L k) + K_us v^2 k``."""
    k_us = understeer_gradient_rad_per_m_per_s2(vehicle)
    return math.atan(vehicle.chassis.wheelbase_m * curvature_per_m) + k_us * speed_m_per_s**2 * curvature_per_m


# --- speed ----------------------------------------------------------------------------------


def speed_profile(path: RoadPath, cap_m_per_s: np.ndarray | float, lateral_limit_m_per_s2: float,
                  accel_m_per_s2: float, decel_m_per_s2: float, start_m_per_s: float | None = None) -> np.ndarray:
    """Target speed at every sample of ``path``: ``min(cap, sqrt(a_y / |k|))``, then limited by
    ``accel`` forward (from ``start`` at s = 0, if given) and by ``decel`` backward."""
    for name, value in (("lateral_limit_m_per_s2", lateral_limit_m_per_s2), ("accel_m_per_s2", accel_m_per_s2),
                        ("decel_m_per_s2", decel_m_per_s2)):
        if not value > 0.0:
            raise ValueError(f"{name}: must be > 0, got {value!r}")
    k = np.abs(path.curvature_per_m)
    v = np.minimum(np.broadcast_to(np.asarray(cap_m_per_s, dtype=float), k.shape),
                   np.sqrt(lateral_limit_m_per_s2 / np.maximum(k, 1e-9)))
    ds = np.diff(path.s_m)
    if start_m_per_s is not None:
        v[0] = min(v[0], start_m_per_s)
    for i in range(ds.size):
        v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2.0 * accel_m_per_s2 * ds[i]))
    for i in range(ds.size - 1, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * decel_m_per_s2 * ds[i]))
    return v


@dataclass(frozen=True)
class Stop:
    """Come to rest at arc length ``s_m`` (stop line), wait ``dwell_s``, then drive on."""

    s_m: float
    dwell_s: float


# --- steering -------------------------------------------------------------------------------


class HumanSteering:
    """Reaction delay (FIFO of driver updates) followed by a steering-wheel rate limit."""

    def __init__(self, delay_s: float, max_rate_rad_per_s: float, dt_s: float = DRIVER_DT_S) -> None:
        n = round(delay_s / dt_s)
        self._fifo: deque[float] = deque([0.0] * n)
        self._max_step = max_rate_rad_per_s * dt_s
        self.angle_rad = 0.0

    def __call__(self, command_rad: float) -> float:
        """Push this update's intended angle; return the angle at the wheel now."""
        self._fifo.append(command_rad)
        wanted = self._fifo.popleft()
        self.angle_rad += min(max(wanted - self.angle_rad, -self._max_step), self._max_step)
        return self.angle_rad

    def hold(self, angle_rad: float) -> None:
        """Set the wheel to ``angle_rad`` (a steering robot takes over) and fill the FIFO with it."""
        self.angle_rad = angle_rad
        for i in range(len(self._fifo)):
            self._fifo[i] = angle_rad


class PreviewSteering:
    """Preview path follower: curvature feedforward plus pure-pursuit feedback on the look-ahead
    error, both evaluated where the car will be when the command takes effect (constant speed
    and yaw rate over ``prediction_time_s``: the driver's internal model of the car).

    With the predicted lateral error ``e`` (+ left of the path) and heading error ``psi_e``, the
    look-ahead point ``L_d = L_min + T_p v`` ahead is off the path by ``e + L_d sin(psi_e)``; pure
    pursuit turns that into the curvature correction ``-2 (e + L_d sin psi_e) / L_d^2``, added to
    the path curvature; the road-wheel angle is ``atan(L k) + K_us v^2 k``.
    Keeps track of the arc length reached on the path.
    """

    def __init__(self, vehicle: Vehicle, path: RoadPath, params: DriverParams) -> None:
        self.vehicle, self.path, self.params = vehicle, path, params
        self._k_us = understeer_gradient_rad_per_m_per_s2(vehicle)
        self.s_m: float | None = None
        self.lateral_error_m = 0.0

    def track(self, state: VehicleState) -> float:
        """Update and return the arc length of the point nearest the centre of gravity."""
        e, _, s = self.path.lateral_error_and_heading(state.x_m, state.y_m, self.s_m)
        self.s_m, self.lateral_error_m = s, e
        return s

    def steering_wheel_angle_rad(self, state: VehicleState) -> float:
        v = max(state.speed_m_per_s, 0.0)
        tau, r = self.params.prediction_time_s, state.yaw_rate_rad_per_s
        half = 0.5 * r * tau
        chord = v * tau * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
        px = state.x_m + chord * math.cos(state.yaw_rad + half)
        py = state.y_m + chord * math.sin(state.yaw_rad + half)
        s = self.track(state)
        e, heading, s_p = self.path.lateral_error_and_heading(px, py, s)
        e -= self.params.lane_offset_m
        k_path = self.path.curvature_at(s_p)
        look = self.params.min_lookahead_m + self.params.preview_time_s * v
        offset = e + look * math.sin(state.yaw_rad + 2.0 * half - heading)
        k = k_path - 2.0 * offset / (look * look)
        delta = math.atan(self.vehicle.chassis.wheelbase_m * k) + self._k_us * v * v * k
        return self.vehicle.steering.ratio * delta


# --- drivers --------------------------------------------------------------------------------


class PathDriver:
    """Closed-loop driver: preview steering on ``path``, speed from ``profile`` (m/s at each path
    sample), optional stops, throttle modulation on wheel spin, and coasting (no drive, no
    brake) beyond arc length ``coast_from_s_m``."""

    def __init__(self, vehicle: Vehicle, path: RoadPath, profile: np.ndarray, params: DriverParams,
                 stops: tuple[Stop, ...] = (), coast_from_s_m: float | None = None) -> None:
        if profile.shape != path.s_m.shape:
            raise ValueError(f"profile: needs one speed per path sample ({path.s_m.size}), got {profile.shape}")
        self.vehicle, self.path, self.profile, self.params = vehicle, path, profile, params
        self.follower = PreviewSteering(vehicle, path, params)
        self.arms = HumanSteering(params.reaction_delay_s, params.max_steering_rate_rad_per_s)
        self.speed = SpeedController(vehicle, params.speed_kp_per_s, params.speed_ki_per_s2)
        self.traction = TractionLimiter(vehicle)
        self._stops = sorted(stops, key=lambda st: st.s_m)
        self._stopped_since: float | None = None
        self._launch_t: float | None = None
        self.coast_from_s_m = coast_from_s_m

    def target_speed_m_per_s(self, state: VehicleState, s: float) -> float:
        ahead = s + self.params.speed_preview_s * max(state.speed_m_per_s, 0.0)
        v = float(np.interp(ahead, self.path.s_m, self.profile))
        if self._stops:
            gap = self._stops[0].s_m - s
            v = min(v, math.sqrt(2.0 * STOP_DECEL_M_PER_S2 * max(gap - 0.5, 0.0)))
            if self._stopped_since is None and gap < 3.0 and state.speed_m_per_s < 0.2:
                self._stopped_since = state.t_s
            if self._stopped_since is not None:
                if state.t_s - self._stopped_since < self._stops[0].dwell_s:
                    return 0.0
                self._stops.pop(0)
                self._stopped_since = None
                self._launch_t = state.t_s
        if self._launch_t is not None:
            v = min(v, 0.5 + PULL_AWAY_M_PER_S2 * (state.t_s - self._launch_t))
        return v

    def longitudinal(self, state: VehicleState, s: float) -> tuple[float, float]:
        """(drive torque, brake torque) in N m."""
        if self.coast_from_s_m is not None and s >= self.coast_from_s_m:
            return 0.0, 0.0
        target = self.target_speed_m_per_s(state, s)
        t = self.speed.torque(target, state.speed_m_per_s, DRIVER_DT_S)
        if target == 0.0 and state.speed_m_per_s < 0.5:  # hold the car at rest
            return 0.0, HOLD_BRAKE_SHARE * self.vehicle.brakes.max_torque_Nm
        return self.traction(max(t, 0.0), state.tires), max(-t, 0.0)

    def steering(self, state: VehicleState) -> float:
        return self.arms(self.follower.steering_wheel_angle_rad(state))

    def controls(self, state: VehicleState) -> Controls:
        sw = self.steering(state)
        drive, brake = self.longitudinal(state, self.follower.s_m)
        return Controls(sw, drive, brake)


@dataclass(frozen=True)
class SteeringProgram:
    """Open-loop steering-wheel angle (rad) against time since its start (s), linear between points."""

    t_s: tuple[float, ...]
    angle_rad: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.t_s) != len(self.angle_rad) or len(self.t_s) < 2 or any(b <= a for a, b in zip(self.t_s, self.t_s[1:])):
            raise ValueError("t_s: needs >= 2 strictly increasing times, one per angle_rad")

    def __call__(self, t_s: float) -> float:
        return float(np.interp(t_s, self.t_s, self.angle_rad))


def fishhook_program(amplitude_rad: float, rate_rad_per_s: float = math.radians(720.0), dwell_s: float = 0.25,
                     hold_s: float = 3.0, direction: int = 1) -> SteeringProgram:
    """NHTSA fishhook: steer to ``A`` at ``rate``, dwell, counter-steer to ``-A``, hold, back to 0."""
    a = direction * amplitude_rad
    t1 = amplitude_rad / rate_rad_per_s
    t2 = t1 + dwell_s
    t3 = t2 + 2.0 * t1
    t4 = t3 + hold_s
    return SteeringProgram((0.0, t1, t2, t3, t4, t4 + t1), (0.0, a, a, -a, -a, 0.0))


def sine_with_dwell_program(amplitude_rad: float, frequency_hz: float = 0.7, dwell_s: float = 0.5,
                            direction: int = 1, samples: int = 200) -> SteeringProgram:
    """FMVSS 126 sine with dwell: ``A sin(2 pi f t)`` to the second peak (3/4 period), hold ``-A``
    for ``dwell_s``, then the last quarter period back to zero."""
    period = 1.0 / frequency_hz
    t_a = np.linspace(0.0, 0.75 * period, samples)
    t_b = np.linspace(0.75 * period, period, samples // 3)
    t = np.concatenate([t_a, t_b + dwell_s])
    a = direction * amplitude_rad * np.sin(2.0 * np.pi * frequency_hz * np.concatenate([t_a, t_b]))
    return SteeringProgram(tuple(t.tolist()), tuple(a.tolist()))


class OpenLoopDriver(PathDriver):
    """RoadPath following at the entry speed until time ``start_s``; then a steering robot plays
    ``program`` on top of the last closed-loop angle (the straight-running trim) with the throttle
    released (coasting), and holds the trim after it."""

    def __init__(self, vehicle: Vehicle, path: RoadPath, profile: np.ndarray, params: DriverParams,
                 program: SteeringProgram, start_s: float) -> None:
        super().__init__(vehicle, path, profile, params)
        self.program, self.start_s = program, start_s
        self._offset_rad = 0.0

    def controls(self, state: VehicleState) -> Controls:
        if state.t_s < self.start_s:
            c = super().controls(state)
            self._offset_rad = c.steering_wheel_angle_rad
            return c
        sw = self._offset_rad + self.program(state.t_s - self.start_s)
        self.arms.hold(sw)
        return Controls(sw, 0.0, 0.0)


class SlipLimiter:
    """Brake-torque modulator on the worst wheel's slip ratio (one brake line, fixed bias).

    Each update moves the torque by ``gain (slip_worst - target_slip) T_max`` (up while the worst
    wheel slips less than the target, down while it slips more; the rise at most ``T_max`` per
    ``rise_time_s``) and releases it by ``release_factor`` when a wheel's slip falls below
    ``release_slip`` or its circumferential speed drops under ``(1 + release_slip) v``.
    """

    def __init__(self, vehicle: Vehicle, target_slip: float = -0.1, release_slip: float = -0.15, gain: float = 0.5,
                 rise_time_s: float = 0.2, release_factor: float = 0.8) -> None:
        self.max_torque_Nm = vehicle.brakes.max_torque_Nm
        self.target_slip, self.release_slip = target_slip, release_slip
        self.gain, self.release_factor = gain, release_factor
        self._rise = self.max_torque_Nm / rise_time_s * DRIVER_DT_S
        self._radius = np.array([vehicle.front.tire.unloaded_radius_m] * 2 + [vehicle.rear.tire.unloaded_radius_m] * 2)
        self.torque_Nm = 0.0

    def __call__(self, tires: np.ndarray) -> float:
        """Brake torque (N m) for this update from the wheels' slip and speed."""
        loaded = tires[:, T_FZ] > 0.0
        vx = tires[:, T_VX]
        worst = float(np.where(loaded, tires[:, T_KAPPA], 0.0).min())
        radius = self._radius - tires[:, T_DEFL] / 3.0
        collapsed = loaded & (vx > 1.0) & (tires[:, T_OMEGA] * radius < (1.0 + self.release_slip) * vx)
        if worst < self.release_slip or collapsed.any():
            self.torque_Nm *= self.release_factor
        else:
            step = self.gain * (worst - self.target_slip) * self.max_torque_Nm
            self.torque_Nm = min(max(self.torque_Nm + min(step, self._rise), 0.0), self.max_torque_Nm)
        return self.torque_Nm


class TractionLimiter:
    """Throttle modulation on wheel spin: the drive-torque ceiling drops by ``release_factor`` while a
    driven wheel's slip ratio exceeds ``release_slip`` and recovers to the full torque in
    ``recovery_time_s`` once every driven wheel is below ``target_slip`` (an attentive driver, or
    traction control; the drivetrain splits torque equally, so an unloaded wheel spins first)."""

    def __init__(self, vehicle: Vehicle, target_slip: float = 0.08, release_slip: float = 0.15,
                 release_factor: float = 0.7, recovery_time_s: float = 1.0) -> None:
        axle = vehicle.drivetrain.driven_axle
        self._driven = np.array([axle in ("all", "front")] * 2 + [axle in ("all", "rear")] * 2)
        self.max_torque_Nm = vehicle.drivetrain.max_drive_torque_Nm
        self.target_slip, self.release_slip, self.release_factor = target_slip, release_slip, release_factor
        self._recover = self.max_torque_Nm / recovery_time_s * DRIVER_DT_S
        self.ceiling_Nm = self.max_torque_Nm

    def __call__(self, drive_Nm: float, tires: np.ndarray) -> float:
        """The drive torque (N m) allowed this update for the demand ``drive_Nm``."""
        slip = float(tires[self._driven, T_KAPPA].max())
        if slip > self.release_slip:
            self.ceiling_Nm = min(self.ceiling_Nm, drive_Nm) * self.release_factor
        elif slip < self.target_slip:
            self.ceiling_Nm = min(self.max_torque_Nm, self.ceiling_Nm + self._recover)
        return min(drive_Nm, self.ceiling_Nm)


class BrakingDriver(PathDriver):
    """Lane keeping at the entry speed, then at ``brake_at_s`` full braking until the car stands, then
    holding it: a panic stop, the full pedal reached in ``PANIC_BRAKE_RISE_S``, where the car has ABS
    (it modulates each wheel), else through the slip limiter."""

    def __init__(self, vehicle: Vehicle, path: RoadPath, profile: np.ndarray, params: DriverParams,
                 brake_at_s: float) -> None:
        super().__init__(vehicle, path, profile, params)
        self.brake_at_s = brake_at_s
        self.limiter = SlipLimiter(vehicle)

    def controls(self, state: VehicleState) -> Controls:
        if state.t_s < self.brake_at_s:
            return super().controls(state)
        sw = self.steering(state)
        full = self.vehicle.brakes.max_torque_Nm
        if state.speed_m_per_s < 0.3:
            return Controls(sw, 0.0, full)
        if self.vehicle.chassis_control.abs:
            return Controls(sw, 0.0, full * min(1.0, (state.t_s - self.brake_at_s) / PANIC_BRAKE_RISE_S))
        return Controls(sw, 0.0, self.limiter(state.tires))


class DistractedDriver(PathDriver):
    """Lane keeping, then distracted from ``distract_at_s``: the wheel is held at
    ``drift_angle_rad`` and the car drifts off the lane; once the car's centre is
    ``notice_offset_m`` off the lane centre the driver notices (after the reaction delay), jerks the
    wheel to ``overcorrect_angle_rad`` at ``jerk_rate_rad_per_s`` and holds it ``overcorrect_hold_s``,
    then recovers in closed loop as a startled driver (``recovery`` gains: short preview, fast hands),
    which counter-steers hard."""

    def __init__(self, vehicle: Vehicle, path: RoadPath, profile: np.ndarray, params: DriverParams,
                 distract_at_s: float, drift_angle_rad: float, notice_offset_m: float,
                 overcorrect_angle_rad: float, overcorrect_hold_s: float, jerk_rate_rad_per_s: float,
                 recovery: DriverParams) -> None:
        super().__init__(vehicle, path, profile, params)
        self.distract_at_s, self.drift_angle_rad = distract_at_s, drift_angle_rad
        self.notice_offset_m, self.overcorrect_angle_rad = notice_offset_m, overcorrect_angle_rad
        self.overcorrect_hold_s, self.jerk_rate_rad_per_s = overcorrect_hold_s, jerk_rate_rad_per_s
        self.recovery = recovery
        self.phase = "lane_keeping"
        self._since = 0.0
        self.noticed_at_s: float | None = None

    def _toward(self, target_rad: float, rate_rad_per_s: float) -> float:
        a = self.arms.angle_rad
        step = rate_rad_per_s * DRIVER_DT_S
        self.arms.hold(a + min(max(target_rad - a, -step), step))
        return self.arms.angle_rad

    def steering(self, state: VehicleState) -> float:
        t = state.t_s
        if self.phase == "lane_keeping":
            if t < self.distract_at_s:
                return super().steering(state)
            self.phase = "distracted"
        self.follower.track(state)
        if self.phase == "distracted":
            if self.noticed_at_s is None and abs(self.follower.lateral_error_m) >= self.notice_offset_m:
                self.noticed_at_s = t
            if self.noticed_at_s is None or t - self.noticed_at_s < self.params.reaction_delay_s:
                return self._toward(self.drift_angle_rad, self.params.max_steering_rate_rad_per_s)
            self.phase, self._since = "overcorrecting", t
        if self.phase == "overcorrecting":
            ramp = abs(self.overcorrect_angle_rad - self.drift_angle_rad) / self.jerk_rate_rad_per_s
            if t - self._since < ramp + self.overcorrect_hold_s:
                return self._toward(self.overcorrect_angle_rad, self.jerk_rate_rad_per_s)
            self.phase = "recovering"
            held = self.arms.angle_rad
            self.follower = PreviewSteering(self.vehicle, self.path, self.recovery)
            self.follower.track(state)
            self.arms = HumanSteering(self.recovery.reaction_delay_s, self.recovery.max_steering_rate_rad_per_s)
            self.arms.hold(held)
        return super().steering(state)
