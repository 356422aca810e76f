"""Single-beam ToF sensor and ToF scan plans.

The beam leaves the sensor origin along the sensor frame's +z. A reading is
the exact distance to the worn surface (same intersection as the renderer)
plus Gaussian noise (repeatability). Readings outside
``[min_range_mm, max_range_mm]`` or that miss the part are flagged
``valid = False`` with ``distance_mm = NaN``: never clipped to the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from lmdrepair.errors import ParameterError
from lmdrepair.geometry.rotations import matrix_from_wpr, wpr_from_matrix
from lmdrepair.geometry.frames import xyzwpr_from_pose
from lmdrepair.sim.camera import radial_pose
from lmdrepair.sim.config import ToFConfig, ToFScanPlan, ToFTarget
from lmdrepair.sim.workpiece import Workpiece

TWO_PI = 2.0 * math.pi


def beam_distance(part: Workpiece, origins_w: np.ndarray, dirs_w: np.ndarray, angles_deg: np.ndarray,
                  march_steps: int = 16, refine_iters: int = 30) -> np.ndarray:
    """Exact distance (mm, inf if missed) along unit beams ``(N, 3)`` from ``(N, 3)`` world origins
    to the part turned by ``angles_deg`` ``(N,)`` (side surface and end caps)."""
    o = np.asarray(origins_w, float)
    d = np.asarray(dirs_w, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    a = np.radians(np.asarray(angles_deg, float))
    ca, sa = np.cos(-a), np.sin(-a)
    # into the part frame
    op = np.column_stack([ca * o[:, 0] - sa * o[:, 1], sa * o[:, 0] + ca * o[:, 1], o[:, 2]])
    dp = np.column_stack([ca * d[:, 0] - sa * d[:, 1], sa * d[:, 0] + ca * d[:, 1], d[:, 2]])
    R, L = part.radius_mm, part.length_mm
    inside = (np.hypot(op[:, 0], op[:, 1]) <= R) & (op[:, 2] >= 0) & (op[:, 2] <= L)
    if np.any(inside):
        raise ParameterError("sensor pose: the beam origin is inside the part")
    A = dp[:, 0] ** 2 + dp[:, 1] ** 2
    B = 2 * (op[:, 0] * dp[:, 0] + op[:, 1] * dp[:, 1])
    C = op[:, 0] ** 2 + op[:, 1] ** 2 - R * R
    disc = B * B - 4 * A * C
    ok = (disc >= 0) & (A > 1e-15)
    As = np.where(A > 1e-15, A, 1.0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    t_in, t_out = (-B - sq) / (2 * As), (-B + sq) / (2 * As)
    z_in = op[:, 2] + t_in * dp[:, 2]
    side = ok & (t_in > 0) & (z_in >= 0) & (z_in <= L)
    t_cap = np.full(len(o), np.inf)
    for zc in (0.0, L):
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = (zc - op[:, 2]) / dp[:, 2]
        okc = np.isfinite(tc) & (tc > 0)
        xc = op[:, 0] + np.where(okc, tc, 0) * dp[:, 0]
        yc = op[:, 1] + np.where(okc, tc, 0) * dp[:, 1]
        okc &= xc * xc + yc * yc <= R * R
        t_cap = np.where(okc & (tc < t_cap), tc, t_cap)
    use_side = side & (t_in <= t_cap)
    out = np.where(use_side, t_in, t_cap)
    k = np.nonzero(use_side)[0]
    if k.size and part.features:
        Dm = part.max_depth_mm
        t0 = t_in[k]
        t1 = t_out[k].copy()
        Rm = R - Dm - 1e-6  # a hair inside the deepest point so g(t1) < 0
        cm = op[k, 0] ** 2 + op[k, 1] ** 2 - Rm * Rm
        dm = B[k] ** 2 - 4 * A[k] * cm
        okm = dm >= 0
        tm = (-B[k] - np.sqrt(np.where(okm, dm, 0.0))) / (2 * A[k])
        t1 = np.where(okm & (tm > t0), tm, t1)
        P = op[k] + t0[:, None] * dp[k]
        worn = part.depth_rad(np.arctan2(P[:, 1], P[:, 0]), P[:, 2]) > 0
        if worn.any():
            kk = k[worn]
            # march each beam in its own part frame: origins differ per beam
            t = _march_many(part, op[kk], dp[kk], t0[worn], t1[worn], march_steps, refine_iters)
            out[kk] = np.where(np.isfinite(t), t, np.inf)
    return out


def _march_many(part, o, d, t0, t1, steps, iters):
    """Root of ``rho - r(theta, z)`` along rays with per-ray origins (bisection after a march)."""
    R = part.radius_mm

    def g(t, sel):
        p = o[sel] + t[:, None] * d[sel]
        return np.hypot(p[:, 0], p[:, 1]) - R + part.depth_rad(np.arctan2(p[:, 1], p[:, 0]), p[:, 2])

    n = len(t0)
    allr = np.arange(n)
    lo, hi = t0.copy(), np.full(n, np.nan)
    found = g(lo, allr) <= 0
    hi[found] = lo[found]
    for s in range(1, steps + 1):
        act = np.nonzero(~found)[0]
        if act.size == 0:
            break
        t = t0[act] + (t1[act] - t0[act]) * (s / steps)
        neg = g(t, act) <= 0
        hi[act[neg]] = t[neg]
        found[act[neg]] = True
        lo[act[~neg]] = t[~neg]
    idx = np.nonzero(found & (hi > lo))[0]
    a, b = lo[idx], hi[idx]
    for _ in range(iters):
        m = 0.5 * (a + b)
        pos = g(m, idx) > 0
        a = np.where(pos, m, a)
        b = np.where(pos, b, m)
    out = np.where(found, hi, np.nan)
    out[idx] = 0.5 * (a + b)
    return out


class ToFSensor:
    """Keyence IL-300-like sensor: exact distance + noise, range-checked."""

    def __init__(self, cfg: ToFConfig | None = None):
        self.cfg = cfg or ToFConfig()
        if self.cfg.min_range_mm >= self.cfg.max_range_mm:
            raise ParameterError(f"ToF min_range_mm ({self.cfg.min_range_mm}) must be below max_range_mm "
                                 f"({self.cfg.max_range_mm})")

    def read(self, part: Workpiece, poses_world: np.ndarray, angles_deg: np.ndarray,
             seed: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Readings for ``(N, 4, 4)`` sensor poses and positioner angles ``(N,)``.

        Returns ``(distance_mm (NaN where invalid), valid (bool), true_distance_mm (inf if missed))``.
        """
        P = np.asarray(poses_world, float).reshape(-1, 4, 4)
        ang = np.broadcast_to(np.asarray(angles_deg, float), (len(P),))
        true = beam_distance(part, P[:, :3, 3], P[:, :3, 2], ang)
        rng = np.random.default_rng(self.cfg.seed if seed is None else seed)
        noisy = true + rng.normal(0.0, self.cfg.noise_mm, len(true)) if self.cfg.noise_mm > 0 else true.copy()
        valid = np.isfinite(noisy) & (noisy >= self.cfg.min_range_mm) & (noisy <= self.cfg.max_range_mm)
        return np.where(valid, noisy, np.nan), valid, true


@dataclass(frozen=True)
class ToFReadings:
    """Readings of a ToF scan, arrays ``(N,)`` / ``(N, 6)``: time s, pose (x y z mm, W P R deg)."""

    timestamp_s: np.ndarray
    segment: np.ndarray
    pose_xyzwpr: np.ndarray
    positioner_deg: np.ndarray
    distance_mm: np.ndarray
    valid: np.ndarray

    def points_part_frame(self) -> np.ndarray:
        """``(M, 3)`` part-frame points of the valid readings (eq. 4.1 with the positioner turn)."""
        v = self.valid
        p = self.pose_xyzwpr[v]
        beam = matrix_from_wpr(p[:, 3], p[:, 4], p[:, 5])[:, :, 2]
        pw = p[:, :3] + self.distance_mm[v, None] * beam
        a = np.radians(self.positioner_deg[v])
        ca, sa = np.cos(-a), np.sin(-a)
        return np.column_stack([ca * pw[:, 0] - sa * pw[:, 1], sa * pw[:, 0] + ca * pw[:, 1], pw[:, 2]])


def run_tof_plan(part: Workpiece, plan: ToFScanPlan, seed: int | None = None) -> ToFReadings:
    """Execute a ToF scan plan: move linearly between targets (position, slerped orientation and
    positioner angle together), sampling at the sensor rate on triggered segments."""
    sensor = ToFSensor(plan.sensor)
    rate = plan.sensor.sampling_rate_hz
    tg = plan.targets
    times, segs, poses, angs = [], [], [], []
    t_start = 0.0
    for i in range(1, len(tg)):
        a, b = tg[i - 1], tg[i]
        pa, pb = np.array([a.x_mm, a.y_mm, a.z_mm]), np.array([b.x_mm, b.y_mm, b.z_mm])
        dur = max(np.linalg.norm(pb - pa) / plan.linear_speed_mm_s,
                  abs(b.positioner_deg - a.positioner_deg) / plan.positioner_speed_deg_s, 1e-6)
        if b.trigger:
            n = int(math.floor(dur * rate)) + 1
            s = np.arange(n) / rate / dur
            s = s[s <= 1.0]
            rots = Rotation.from_euler("xyz", [[a.w_deg, a.p_deg, a.r_deg], [b.w_deg, b.p_deg, b.r_deg]], degrees=True)
            Rm = Slerp([0.0, 1.0], rots)(s).as_matrix()
            pos = pa[None, :] + s[:, None] * (pb - pa)[None, :]
            Ts = np.tile(np.eye(4), (len(s), 1, 1))
            Ts[:, :3, :3], Ts[:, :3, 3] = Rm, pos
            times.append(t_start + s * dur)
            segs.append(np.full(len(s), i))
            poses.append(Ts)
            angs.append(a.positioner_deg + s * (b.positioner_deg - a.positioner_deg))
        t_start += dur
    if not times:
        raise ParameterError("ToF scan plan: no segment has trigger on")
    t = np.concatenate(times)
    T = np.concatenate(poses)
    ang = np.concatenate(angs)
    pose = np.column_stack([T[:, :3, 3], wpr_from_matrix(T[:, :3, :3])])
    dist, valid, _ = sensor.read(part, T, ang, seed=seed)
    return ToFReadings(timestamp_s=t, segment=np.concatenate(segs), pose_xyzwpr=pose, positioner_deg=ang,
                       distance_mm=dist, valid=valid)


def zigzag_tof_plan(part: Workpiece, theta_min_deg: float, theta_max_deg: float, z_min_mm: float, z_max_mm: float,
                    step_mm: float = 5.0, standoff_mm: float = 300.0, sensor_theta_deg: float = 90.0,
                    resolution_deg: float = 0.05, cfg: ToFConfig | None = None) -> ToFScanPlan:
    """A zigzag ToF plan over a (theta, z) box: the sensor stays above the part at world angle
    ``sensor_theta_deg`` looking at the axis; traces turn the positioner from ``theta_min`` to
    ``theta_max`` (part angles) at constant z, links step z by ``step_mm``.

    ``resolution_deg`` sets the positioner speed so that readings are that far apart.
    """
    if not step_mm > 0 or not standoff_mm > 0:
        raise ParameterError("zigzag_tof_plan: step_mm and standoff_mm must be > 0")
    if z_max_mm < z_min_mm:
        raise ParameterError("zigzag_tof_plan: z_max_mm < z_min_mm")
    cfg = cfg or ToFConfig()
    span = (theta_max_deg - theta_min_deg) % 360.0 or 360.0
    nz = int(math.floor((z_max_mm - z_min_mm) / step_mm + 1e-9)) + 1
    targets = []
    for k in range(nz):
        z = z_min_mm + k * step_mm
        T = radial_pose(sensor_theta_deg, z, part.radius_mm + standoff_mm, roll_deg=90.0)
        x, y, zz, w, p, r = xyzwpr_from_pose(T)
        a0 = sensor_theta_deg - theta_min_deg
        a1 = a0 - span
        first, second = (a0, a1) if k % 2 == 0 else (a1, a0)
        targets.append(ToFTarget(x_mm=x, y_mm=y, z_mm=zz, w_deg=w, p_deg=p, r_deg=r, positioner_deg=first,
                                 trigger=False))
        targets.append(ToFTarget(x_mm=x, y_mm=y, z_mm=zz, w_deg=w, p_deg=p, r_deg=r, positioner_deg=second,
                                 trigger=True))
    return ToFScanPlan(targets=targets, linear_speed_mm_s=50.0,
                       positioner_speed_deg_s=resolution_deg * cfg.sampling_rate_hz, sensor=cfg)


__all__ = ["ToFSensor", "ToFReadings", "beam_distance", "run_tof_plan", "zigzag_tof_plan"]
