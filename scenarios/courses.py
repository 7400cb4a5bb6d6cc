"""Reference paths: planar polylines with arc length, heading and curvature (world frame, m, rad).

A path is built from segments whose curvature is linear in arc length (straight: 0, arc:
1/R, clothoid: k0 -> k1), so the heading is exact (quadratic in s) and each sample step is the
chord of a constant-curvature piece (exact for straights and arcs). Curvature is positive to the
left (counter-clockwise). Beyond its ends a path continues as a straight line along its end
headings, so a look-ahead past the end stays defined.

Course layouts:

* ISO 3888-2 double lane change: lane 1 (12 m, 1.1 w + 0.25 wide), gap 13.5 m, lane 3 (11 m,
  w + 1 wide) whose right edge is 1 m left of lane 1's left edge, gap 12.5 m, lane 5 (12 m, 3 m
  wide, at least 1.3 w + 0.25) whose right edge is in line with lane 1's; w the vehicle width.
  The centre-of-gravity path through it is the least-peak-curvature spline that keeps the body
  corners a margin inside the cones (a linear program, :func:`iso3888_2_path`): about 0.026-0.034
  1/m for cars 1.6-2.1 m wide, i.e. 0.6 g already at 50 km/h.
* Formula Student figure-8 skidpad: circles of 15.25 m inner and 21.25 m outer diameter, centres
  18.25 m apart, so the centre lines (radius 15.25/2 + 1.5 = 9.125 m) touch at the crossing
  point; entry along the tangent, two laps clockwise (right circle), two counter-clockwise
  (left circle), exit straight on.
* The asymmetric ellipse: two circles of different radius joined by their external tangents:
  a high-speed corner, a low-speed corner, a long straight and a straight with a slalom.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from suspension_sim.jitcache import cached_njit

SKIDPAD_INNER_DIAMETER_M = 15.25
SKIDPAD_OUTER_DIAMETER_M = 21.25  # inner + 2 x track
SKIDPAD_CENTRE_DISTANCE_M = 18.25
SKIDPAD_TRACK_WIDTH_M = 3.0
SKIDPAD_RADIUS_M = SKIDPAD_INNER_DIAMETER_M / 2.0 + SKIDPAD_TRACK_WIDTH_M / 2.0


@dataclass(frozen=True)
class Straight:
    length_m: float


@dataclass(frozen=True)
class Arc:
    """Circular arc of ``radius_m``; ``angle_rad`` > 0 turns left, < 0 right."""

    radius_m: float
    angle_rad: float


@dataclass(frozen=True)
class Clothoid:
    """Curvature changing linearly from ``curvature_start_per_m`` to ``curvature_end_per_m``."""

    length_m: float
    curvature_start_per_m: float
    curvature_end_per_m: float


Segment = Straight | Arc | Clothoid


def _curvature_law(seg: Segment) -> tuple[float, float, float]:
    """(length, k0, k1) of a segment, validated."""
    if isinstance(seg, Straight):
        length, k0, k1 = seg.length_m, 0.0, 0.0
    elif isinstance(seg, Arc):
        if not seg.radius_m > 0.0:
            raise ValueError(f"radius_m: must be > 0, got {seg.radius_m!r}")
        length = seg.radius_m * abs(seg.angle_rad)
        k0 = k1 = math.copysign(1.0 / seg.radius_m, seg.angle_rad)
    elif isinstance(seg, Clothoid):
        length, k0, k1 = seg.length_m, seg.curvature_start_per_m, seg.curvature_end_per_m
    else:
        raise ValueError(f"segments: expected Straight, Arc or Clothoid, got {type(seg).__name__}")
    if not length > 0.0:
        raise ValueError(f"length_m: every segment needs a positive length, got {length!r} for {seg}")
    return length, k0, k1


def segment_length_m(seg: Segment) -> float:
    return _curvature_law(seg)[0]


@dataclass(frozen=True, eq=False)
class RoadPath:
    """Polyline samples ``s_m`` (arc length from 0), ``x_m``, ``y_m``, ``heading_rad`` (unwrapped),
    ``curvature_per_m``; all 1-D float arrays of equal length."""

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_per_m: np.ndarray

    @classmethod
    def from_segments(cls, segments: tuple[Segment, ...] | list[Segment], x_m: float = 0.0, y_m: float = 0.0,
                      heading_rad: float = 0.0, ds_m: float = 0.1) -> RoadPath:
        """Chain segments from the pose (x, y, heading), sampled at most ``ds_m`` apart."""
        if not segments:
            raise ValueError("segments: need at least one segment")
        s_parts, k_parts, h_parts = [np.zeros(1)], [np.zeros(1)], [np.array([heading_rad])]
        s0, h0 = 0.0, heading_rad
        for seg in segments:
            length, k0, k1 = _curvature_law(seg)
            u = np.linspace(0.0, length, max(1, math.ceil(length / ds_m)) + 1)[1:]
            s_parts.append(s0 + u)
            k_parts.append(k0 + (k1 - k0) * u / length)
            h_parts.append(h0 + k0 * u + 0.5 * (k1 - k0) * u * u / length)
            s0 += length
            h0 = float(h_parts[-1][-1])
        first_k = _curvature_law(segments[0])[1]
        k_parts[0][0] = first_k
        s, k, h = np.concatenate(s_parts), np.concatenate(k_parts), np.concatenate(h_parts)
        dh, ds = np.diff(h), np.diff(s)
        chord = ds * np.sinc(dh / (2.0 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x)
        mid = h[:-1] + 0.5 * dh
        x = np.concatenate([[x_m], x_m + np.cumsum(chord * np.cos(mid))])
        y = np.concatenate([[y_m], y_m + np.cumsum(chord * np.sin(mid))])
        return cls(s, x, y, h, k)

    @classmethod
    def from_points(cls, x_m: np.ndarray, y_m: np.ndarray, ds_m: float = 0.1) -> RoadPath:
        """Resample a smooth, densely sampled curve at equal arc-length steps of about ``ds_m``."""
        x_m, y_m = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
        if x_m.ndim != 1 or x_m.shape != y_m.shape or x_m.size < 3:
            raise ValueError(f"x_m, y_m: need two 1-D arrays of equal length >= 3, got {x_m.shape} and {y_m.shape}")
        chord = np.hypot(np.diff(x_m), np.diff(y_m))
        if np.any(chord <= 0.0):
            raise ValueError("x_m, y_m: consecutive points must differ")
        s_in = np.concatenate([[0.0], np.cumsum(chord)])
        s = np.linspace(0.0, s_in[-1], max(2, math.ceil(s_in[-1] / ds_m)) + 1)
        x, y = np.interp(s, s_in, x_m), np.interp(s, s_in, y_m)
        h = np.unwrap(np.arctan2(np.gradient(y, s), np.gradient(x, s)))
        return cls(s, x, y, h, np.gradient(h, s))

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def sample(self, s_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading, curvature) at arc length ``s``; straight continuation beyond the ends."""
        s = np.asarray(s_m, dtype=float)
        sc = np.clip(s, 0.0, self.length_m)
        h = np.interp(sc, self.s_m, self.heading_rad)
        extra = s - sc
        x = np.interp(sc, self.s_m, self.x_m) + extra * np.cos(h)
        y = np.interp(sc, self.s_m, self.y_m) + extra * np.sin(h)
        k = np.where(extra == 0.0, np.interp(sc, self.s_m, self.curvature_per_m), 0.0)
        return x, y, h, k

    def curvature_at(self, s_m: float) -> float:
        """The curvature of :meth:`sample` at one arc length (1/m), without the position and heading."""
        sc = min(max(s_m, 0.0), self.length_m)
        return float(np.interp(sc, self.s_m, self.curvature_per_m)) if s_m == sc else 0.0

    def lateral_error_and_heading(self, x_m: float, y_m: float, s_hint_m: float | None = None,
                                  window_m: tuple[float, float] = (-10.0, 30.0)) -> tuple[float, float, float]:
        """Nearest point of the path to (x, y): ``(lateral_error_m, heading_rad, s_m)``.

        ``lateral_error_m`` > 0 when the point lies left of the path. With ``s_hint_m`` (the last
        known position along the path) only the window ``s_hint + window_m`` is searched, which
        keeps the query cheap and picks the right branch where a path crosses itself.
        """
        if s_hint_m is None:
            lo, hi = 0, self.s_m.size - 1
        else:
            lo = max(0, int(np.searchsorted(self.s_m, s_hint_m + window_m[0])) - 1)
            hi = min(self.s_m.size - 1, int(np.searchsorted(self.s_m, s_hint_m + window_m[1])) + 1)
            if hi <= lo:
                lo, hi = max(0, self.s_m.size - 2), self.s_m.size - 1
        j, t, s, lateral = _nearest_on_segments(self.s_m, self.x_m, self.y_m, lo, hi, float(x_m), float(y_m))
        # Beyond the ends the path is its straight continuation: measure along that.
        if (j == 0 and t == 0.0) or (j + 1 == self.s_m.size - 1 and t == 1.0):
            k = 0 if j == 0 and t == 0.0 else -1
            h = float(self.heading_rad[k])
            c, sn = math.cos(h), math.sin(h)
            rx, ry = x_m - self.x_m[k], y_m - self.y_m[k]
            along = rx * c + ry * sn
            if (k == 0 and along < 0.0) or (k == -1 and along > 0.0):
                return float(ry * c - rx * sn), h, float(self.s_m[k] + along)
        return lateral, float(np.interp(s, self.s_m, self.heading_rad)), s

    def offset(self, lateral_m: float | np.ndarray) -> RoadPath:
        """The path moved ``lateral_m`` to the left (a constant, or one value per sample)."""
        d = np.broadcast_to(np.asarray(lateral_m, dtype=float), self.s_m.shape)
        nx, ny = -np.sin(self.heading_rad), np.cos(self.heading_rad)
        return RoadPath.from_points(self.x_m + d * nx, self.y_m + d * ny, ds_m=float(np.median(np.diff(self.s_m))))

    def bounds_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the samples."""
        return float(self.x_m.min()), float(self.x_m.max()), float(self.y_m.min()), float(self.y_m.max())


# --- ISO 3888-2 double lane change -----------------------------------------------------------


@dataclass(frozen=True)
class Gate:
    """A cone lane: the vehicle body must stay within ``y_right_m <= y <= y_left_m`` for
    ``x_start_m <= x <= x_end_m``."""

    x_start_m: float
    x_end_m: float
    y_right_m: float
    y_left_m: float


ISO3888_2_LENGTHS_M = (12.0, 13.5, 11.0, 12.5, 12.0)  # lane 1, gap, lane 3, gap, lane 5
ISO3888_2_LANE_OFFSET_M = 1.0  # lane 1 left edge to lane 3 right edge
CONE_SPACING_M = 3.0  # cones along each lane edge (ends included)


def iso3888_2_gates(vehicle_width_m: float, x_start_m: float = 0.0, left: bool = True) -> tuple[Gate, Gate, Gate]:
    """The three cone lanes of ISO 3888-2 for a vehicle ``vehicle_width_m`` wide (lane 1 centred
    on y = 0, entry at ``x_start_m``); ``left`` swerves to the left first."""
    if not vehicle_width_m > 0.0:
        raise ValueError(f"vehicle_width_m: must be > 0, got {vehicle_width_m!r}")
    l1, g1, l3, g2, l5 = ISO3888_2_LENGTHS_M
    w1 = 1.1 * vehicle_width_m + 0.25
    w3 = vehicle_width_m + 1.0
    w5 = max(3.0, 1.3 * vehicle_width_m + 0.25)
    sign = 1.0 if left else -1.0
    c3 = sign * (0.5 * w1 + ISO3888_2_LANE_OFFSET_M + 0.5 * w3)
    c5 = sign * 0.5 * (w5 - w1)
    x3 = x_start_m + l1 + g1
    x5 = x3 + l3 + g2
    return (Gate(x_start_m, x_start_m + l1, -0.5 * w1, 0.5 * w1),
            Gate(x3, x3 + l3, c3 - 0.5 * w3, c3 + 0.5 * w3),
            Gate(x5, x5 + l5, c5 - 0.5 * w5, c5 + 0.5 * w5))


def cone_positions(gates: tuple[Gate, ...]) -> np.ndarray:
    """(n, 2) cone centres (x, y) along both edges of every gate, about 3 m apart."""
    rows = []
    for g in gates:
        n = max(2, round((g.x_end_m - g.x_start_m) / CONE_SPACING_M) + 1)
        xs = np.linspace(g.x_start_m, g.x_end_m, n)
        rows += [np.stack([xs, np.full(n, g.y_left_m)], axis=1), np.stack([xs, np.full(n, g.y_right_m)], axis=1)]
    return np.concatenate(rows)


def gate_violation_m(gates: tuple[Gate, ...], x_m: np.ndarray, y_m: np.ndarray) -> float:
    """Largest signed distance (m) by which a point (x, y) inside a gate's x span lies outside
    that gate's lane: > 0 is a cone hit, < 0 the smallest clearance (-inf if no point is in a gate)."""
    worst = -math.inf
    for g in gates:
        inside = (x_m >= g.x_start_m) & (x_m <= g.x_end_m)
        if inside.any():
            worst = max(worst, float(np.max(y_m[inside] - g.y_left_m)), float(np.max(g.y_right_m - y_m[inside])))
    return worst


def smoothstep5(u: np.ndarray) -> np.ndarray:
    """Quintic 0 -> 1 on [0, 1] with zero slope and curvature at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def lane_change_offsets(s_m: np.ndarray, changes: tuple[tuple[float, float, float], ...]) -> np.ndarray:
    """Lateral offset along a path for lane changes ``(s_start, s_end, delta_y)``, each a quintic
    (curvature-continuous) transition."""
    d = np.zeros_like(s_m)
    for a, b, dy in changes:
        d += dy * smoothstep5((s_m - a) / (b - a))
    return d


@functools.lru_cache(maxsize=64)
def iso3888_2_path(gates: tuple[Gate, Gate, Gate], cg_to_front_m: float, cg_to_rear_m: float, width_m: float,
                   margin_m: float = 0.12, lead_in_m: float = 60.0, run_out_m: float = 60.0,
                   curvature_rise_m: float = 3.0) -> RoadPath:
    """Centre-of-gravity path through the ISO 3888-2 lanes with the least peak curvature whose
    exact body-corner clearance (:func:`path_clearance_m`) is at least ``margin_m``: the linear
    program of :func:`_least_curvature_dlc` is re-solved with its margin raised by the shortfall of
    its small-angle geometry until the clearance is within 5 mm of ``margin_m`` (at most 4 times)."""
    args = (gates, cg_to_front_m, cg_to_rear_m, width_m)
    lp_margin = margin_m
    for _ in range(4):
        path = _least_curvature_dlc(*args, lp_margin, lead_in_m, run_out_m, curvature_rise_m)
        shortfall = margin_m - path_clearance_m(path, *args)
        if shortfall <= 0.005:
            break
        lp_margin += shortfall
    return path


def _least_curvature_dlc(gates: tuple[Gate, Gate, Gate], cg_to_front_m: float, cg_to_rear_m: float, width_m: float,
                         margin_m: float, lead_in_m: float, run_out_m: float, curvature_rise_m: float) -> RoadPath:
    """Centre-of-gravity path through the ISO 3888-2 lanes with the least peak curvature.

    ``y(x)`` is a clamped cubic spline (knots every 3 m through the course) chosen by a linear
    program: minimise ``max |y''|`` subject to the body corners at the axles (``cg_to_front_m``
    ahead, ``cg_to_rear_m`` behind, ``width_m`` wide; small-angle geometry) staying ``margin_m``
    inside every lane, ``|y'''| <= max |y''| / curvature_rise_m`` (a curvature reversal takes at
    least twice that distance, as a human steering rate allows), a straight approach on the
    centre line of lane 1 and a straight exit inside lane 5.
    """
    from scipy.interpolate import CubicSpline
    from scipy.optimize import linprog

    g1, g3, g5 = gates
    x0, x1 = g1.x_start_m - lead_in_m, g5.x_end_m + run_out_m
    knots = np.concatenate([[x0], np.arange(g1.x_start_m - 12.0, g5.x_end_m + 12.0, 3.0), [x1]])
    xs = np.arange(x0, x1, 0.25)
    n = knots.size
    basis = np.empty((4, xs.size, n))
    for j in range(n):
        unit = np.zeros(n)
        unit[j] = 1.0
        spline = CubicSpline(knots, unit, bc_type="clamped")
        for d in range(4):
            basis[d, :, j] = spline(xs, d)
    rows, limits = [], []

    def bound(a: np.ndarray, ub: float | np.ndarray, t_coef: float = 0.0) -> None:
        """Add rows ``a @ y + t_coef * t <= ub``."""
        rows.append(np.hstack([a, np.full((a.shape[0], 1), t_coef)]))
        limits.append(np.broadcast_to(ub, a.shape[0]))

    for sign in (1.0, -1.0):
        bound(sign * basis[2], 0.0, -1.0)
        bound(sign * basis[3], 0.0, -1.0 / curvature_rise_m)
    for lx in (cg_to_front_m, -cg_to_rear_m):
        corner = basis[0] + lx * basis[1]
        xc = xs + lx
        for ly in (0.5 * width_m, -0.5 * width_m):
            for g in gates:
                m = (xc >= g.x_start_m) & (xc <= g.x_end_m)
                bound(corner[m], g.y_left_m - margin_m - ly)
                bound(-corner[m], ly - g.y_right_m - margin_m)
    approach = xs + cg_to_front_m <= g1.x_start_m
    bound(basis[0][approach], 0.01)
    bound(-basis[0][approach], 0.01)
    exit_ = xs - cg_to_rear_m >= g5.x_end_m
    bound(basis[0][exit_], g5.y_left_m - margin_m - 0.5 * width_m)
    bound(-basis[0][exit_], -(g5.y_right_m + margin_m + 0.5 * width_m))
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(limits), bounds=[(None, None)] * n + [(0.0, None)],
                  method="highs")
    if res.status != 0:
        raise ValueError(f"margin_m: no path keeps {margin_m} m inside the ISO 3888-2 lanes for width {width_m} m ({res.message})")
    xx = np.arange(x0, x1, 0.02)
    return RoadPath.from_points(xx, CubicSpline(knots, res.x[:-1], bc_type="clamped")(xx))


def body_corners_xy(x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, cg_to_front_m: float, cg_to_rear_m: float,
                    width_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """World (x, y) of the body corners at the front and rear axle, for CG poses (x, y, yaw)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return [(x_m + lx * c - ly * s, y_m + lx * s + ly * c)
            for lx in (cg_to_front_m, -cg_to_rear_m) for ly in (0.5 * width_m, -0.5 * width_m)]


def path_clearance_m(path: RoadPath, gates: tuple[Gate, ...], cg_to_front_m: float, cg_to_rear_m: float, width_m: float) -> float:
    """Smallest clearance (m) of the body corners to the cones for a car on ``path`` without sideslip."""
    corners = body_corners_xy(path.x_m, path.y_m, path.heading_rad, cg_to_front_m, cg_to_rear_m, width_m)
    return -max(gate_violation_m(gates, px, py) for px, py in corners)


# --- Formula Student courses ---------------------------------------------------------------


def skidpad_figure8(entry_m: float = 15.0, exit_m: float = 25.0, laps: int = 2,
                    radius_m: float = SKIDPAD_RADIUS_M) -> tuple[RoadPath, dict[str, tuple[float, float]]]:
    """Figure-8 skidpad centre line from (-entry_m, 0) heading +x through the crossing point at
    the origin: ``laps`` clockwise on the right circle, ``laps`` counter-clockwise on the left
    circle, then straight on. Returns the path and the arc-length span of every lap
    (``right_1``, ..., ``left_<laps>``)."""
    lap = 2.0 * math.pi
    segs: list[Segment] = [Straight(entry_m)]
    segs += [Arc(radius_m, -lap)] * laps + [Arc(radius_m, lap)] * laps + [Straight(exit_m)]
    path = RoadPath.from_segments(segs, x_m=-entry_m)
    lap_len = radius_m * lap
    spans = {}
    for side, base in (("right", 0), ("left", laps)):
        for i in range(laps):
            s0 = entry_m + (base + i) * lap_len
            spans[f"{side}_{i + 1}"] = (s0, s0 + lap_len)
    return path, spans


def slalom(radius_m: float, angle_rad: float, gates: int) -> list[Segment]:
    """Slalom arcs: per gate ``+a, -2a, +a`` (alternating side), so every gate pass returns to
    the entry line and heading."""
    out: list[Segment] = []
    for i in range(gates):
        a = angle_rad if i % 2 == 0 else -angle_rad
        out += [Arc(radius_m, a), Arc(radius_m, -2.0 * a), Arc(radius_m, a)]
    return out


def _span_x(segments: list[Segment]) -> float:
    """Distance along the entry heading covered by a chain of segments (for closing loops)."""
    p = RoadPath.from_segments(segments, ds_m=0.05)
    return float(p.x_m[-1])


def asymmetric_ellipse(fast_radius_m: float = 22.0, slow_radius_m: float = 9.0, centre_distance_m: float = 70.0,
                       slalom_radius_m: float = 15.0, slalom_angle_rad: float = 0.2, slalom_gates: int = 4,
                       laps: int = 2) -> tuple[RoadPath, dict[str, tuple[float, float]]]:
    """Closed loop (counter-clockwise, driven ``laps`` times) from the start of the long straight at
    the origin heading +x: long straight, high-speed corner (``fast_radius_m``), a straight with a
    slalom, low-speed corner (``slow_radius_m``). Returns the path and the arc-length span of each
    feature of the first lap (``straight``, ``fast_corner``, ``slalom``, ``slow_corner``)."""
    r1, r2, d = fast_radius_m, slow_radius_m, centre_distance_m
    if not r1 > r2 > 0.0 or not d > r1 + r2:
        raise ValueError(f"fast_radius_m > slow_radius_m > 0 and centre_distance_m > their sum required, got {r1}, {r2}, {d}")
    beta = math.asin((r1 - r2) / d)
    tangent = math.sqrt(d * d - (r1 - r2) ** 2)
    wiggle = slalom(slalom_radius_m, slalom_angle_rad, slalom_gates)
    rest = tangent - _span_x(wiggle)
    if rest <= 10.0:
        raise ValueError(f"centre_distance_m: {d} leaves no room for the slalom ({rest:.1f} m of straight)")
    fast = Arc(r1, math.pi + 2.0 * beta)
    slow = Arc(r2, math.pi - 2.0 * beta)
    one_lap: list[Segment] = [Straight(tangent), fast, Straight(0.5 * rest), *wiggle, Straight(0.5 * rest), slow]
    path = RoadPath.from_segments(one_lap * laps)
    spans = {"straight": (0.0, tangent), "fast_corner": (tangent, tangent + r1 * fast.angle_rad)}
    s_sl = spans["fast_corner"][1] + 0.5 * rest
    s_sl_end = s_sl + sum(segment_length_m(w) for w in wiggle)
    spans["slalom"] = (s_sl, s_sl_end)
    spans["slow_corner"] = (s_sl_end + 0.5 * rest, s_sl_end + 0.5 * rest + r2 * slow.angle_rad)
    return path, spans


@cached_njit()
def _nearest_on_segments(s_m: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, lo: int, hi: int, x: float, y: float) -> tuple[int, float, float, float]:
    """Nearest point to (x, y) on the polyline segments lo..hi - 1 (the first of equals): (segment j, its parameter t
    in [0, 1], arc length s, signed distance, + left of the segment's direction)."""
    best, j, t_best, ex_best, ey_best = np.inf, lo, 0.0, 0.0, 0.0
    for i in range(lo, hi):
        dx, dy = x_m[i + 1] - x_m[i], y_m[i + 1] - y_m[i]
        t = ((x - x_m[i]) * dx + (y - y_m[i]) * dy) / (dx * dx + dy * dy)
        t = min(max(t, 0.0), 1.0)
        ex, ey = x - (x_m[i] + t * dx), y - (y_m[i] + t * dy)
        d2 = ex * ex + ey * ey
        if d2 < best:
            best, j, t_best, ex_best, ey_best = d2, i, t, ex, ey
    dx, dy = x_m[j + 1] - x_m[j], y_m[j + 1] - y_m[j]
    s = s_m[j] + t_best * (s_m[j + 1] - s_m[j])
    return j, t_best, s, (dx * ey_best - dy * ex_best) / math.sqrt(dx * dx + dy * dy)
