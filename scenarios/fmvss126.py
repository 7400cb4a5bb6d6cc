"""FMVSS 126 (49 CFR 571.126, S5.2) criteria of one sine-with-dwell run.

Times from the steering program: beginning of steer (BOS), the steering reversal (the first sign
change of the steering-wheel angle) and completion of steer (COS, the end of the program).

* Lateral stability: the yaw rate 1.00 s and 1.75 s after COS must not exceed 35 % and 20 % of
  ``r_peak``, the first local peak of the yaw rate produced by the steering reversal (the peak of
  the second lobe's sign after the reversal); ratios are signed, so a yaw rate that has already
  crossed zero gives a negative ratio.
* Responsiveness: the lateral displacement of the CG from its straight path at BOS (in the
  direction of the first steer), 1.07 s after BOS, at least 1.83 m for a GVWR up to 3,500 kg and
  1.52 m above.

The yaw rate is filtered as the standard asks: a 6 Hz Butterworth applied forward and backward
(12-pole, phaseless).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from suspension_sim.rawrun import RawRun

YAW_RATIO_1S_MAX = 0.35
YAW_RATIO_1P75S_MAX = 0.20
DISPLACEMENT_AFTER_BOS_S = 1.07
DISPLACEMENT_MIN_M = 1.83  # GVWR <= 3,500 kg
DISPLACEMENT_MIN_HEAVY_M = 1.52  # GVWR > 3,500 kg
HEAVY_GVWR_KG = 3500.0
YAW_FILTER_HZ = 6.0


@dataclass(frozen=True)
class Fmvss126Result:
    """The three criteria of one run and whether it passed them."""

    peak_yaw_rate_rad_per_s: float
    yaw_rate_ratio_1s: float
    yaw_rate_ratio_1p75s: float
    lateral_displacement_m: float
    displacement_limit_m: float

    @property
    def passed(self) -> bool:
        return bool(self.yaw_rate_ratio_1s <= YAW_RATIO_1S_MAX and self.yaw_rate_ratio_1p75s <= YAW_RATIO_1P75S_MAX
                    and self.lateral_displacement_m >= self.displacement_limit_m)

    def to_dict(self) -> dict[str, float | bool]:
        return {**asdict(self), "passed": self.passed}


def sine_with_dwell_criteria(time_s: np.ndarray, yaw_rate_rad_per_s: np.ndarray, lateral_m: np.ndarray, bos_s: float,
                             reversal_s: float, cos_s: float, direction: int, gvwr_kg: float) -> Fmvss126Result:
    """The criteria from a yaw-rate trace (filtered here) and the lateral displacement from the path at BOS
    (+ left); ``direction`` is the sign of the first steer (+1 left). NaN ratios if the reversal makes no peak."""
    t = np.asarray(time_s, dtype=float)
    if t[-1] < cos_s + 1.75:
        raise ValueError(f"time_s: the run ends at {t[-1]:.2f} s, before COS + 1.75 s = {cos_s + 1.75:.2f} s")
    rate = 1.0 / float(np.median(np.diff(t)))
    r = sosfiltfilt(butter(6, YAW_FILTER_HZ, fs=rate, output="sos"), np.asarray(yaw_rate_rad_per_s, dtype=float))
    s = -direction * r  # positive in the second lobe's sense
    after = np.flatnonzero(t >= reversal_s)
    peaks = [k for k in after[1:-1] if s[k] > 0.0 and s[k] >= s[k - 1] and s[k] >= s[k + 1]]
    peak = float(s[peaks[0]]) if peaks else float("nan")
    r_1s, r_1p75s = np.interp([cos_s + 1.0, cos_s + 1.75], t, s)
    lat = float(direction * np.interp(bos_s + DISPLACEMENT_AFTER_BOS_S, t, lateral_m))
    return Fmvss126Result(peak, float(r_1s) / peak, float(r_1p75s) / peak, lat,
                          DISPLACEMENT_MIN_HEAVY_M if gvwr_kg > HEAVY_GVWR_KG else DISPLACEMENT_MIN_M)


def fmvss126(raw: RawRun, gvwr_kg: float) -> Fmvss126Result:
    """The criteria of a ``sine_with_dwell`` run (its scenario parameters give BOS, the program and the
    direction); the yaw rate is the chassis gyro's z axis, the path the heading at BOS."""
    p = raw.params
    if "program_t_s" not in p or "steer_at_s" not in p:
        raise ValueError(f"run {raw.scenario_name}: not an open-loop steering run (no program_t_s / steer_at_s)")
    bos = float(p["steer_at_s"])
    prog_t, prog_a = np.asarray(p["program_t_s"], dtype=float), np.asarray(p["program_angle_rad"], dtype=float)
    first = np.sign(prog_a[np.flatnonzero(prog_a != 0.0)[0]])
    reversal = bos + float(prog_t[np.flatnonzero(np.sign(prog_a) == -first)[0]])
    yaw_rate = raw.sensor("imu_gyro")[:, 2]
    w, x, y, z = (raw.chassis_quat[:, i].astype(float) for i in range(4))
    heading = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    k0 = int(np.searchsorted(raw.time_s, bos))
    d = raw.chassis_pos[:, :2] - raw.chassis_pos[k0, :2]
    lateral = -d[:, 0] * np.sin(heading[k0]) + d[:, 1] * np.cos(heading[k0])
    return sine_with_dwell_criteria(raw.time_s, yaw_rate, lateral, bos, reversal, bos + float(prog_t[-1]), int(first), gvwr_kg)
