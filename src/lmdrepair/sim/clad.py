"""Deposition simulation: clad a scanned damaged surface along planned tool-paths, measure the result.

The judge of a repair plan (``lmdrepair sim clad``). The damaged surface (the
scan, unwrapped and meshed exactly as the planner did, from the parameters and
seam in ``plan.json``) becomes a height field ``h(u, v)`` on a regular grid.
Every clad of ``toolpaths.csv`` then deposits, in file order (cladding order),
a bead on the current height field:

* **single bead** (Nenadl et al. 2014, *Physics Procedia* 56, 220-227: the
  parabola fits measured single-track cross-sections): a parabola of width
  ``w`` (the clad width) and, on a flat substrate, peak height
  ``H = 1.5 A / w`` for the cross-section area ``A``.
* **area** per unit length is proportional to powder feed / speed:
  ``A = A_nom * v_nom / v`` with the point's speed ``v``. Calibration: at the
  nominal speed overlapping beads at the layer's pitch build exactly one
  layer thickness, ``A_nom = t * pitch`` (the planner's speed rule: "nominal
  speed deposits one full layer"); i.e. a single bead at nominal speed has
  peak height ``1.5 t pitch / w``. ``bead_height_mm`` overrides this with a
  fixed single-bead peak height at nominal speed.
* **overlap** (Ocelik, Nenadl, Palavra, De Hosson 2014, *Surf. Coat.
  Technol.* 242, 54-61, the "overlapping bead fills the valley" model): the
  new bead keeps the single bead's parabolic free surface, lifted until the
  material between it and the current surface (the previous beads, the
  slope) equals ``A``: ``h' = max(h, c - 4H y^2 / w^2)`` with ``c`` solved per
  station by bisection. So a bead on a slope or beside its neighbour fills the
  low side first, and beads stack layer on layer.

Stations are taken every half pixel along each clad, cross-sections sampled
every half pixel across it, and written back to the nearest pixel (max), so
every pixel under a bead is reached. Lengths are in the unwrapped frame at
the build radius (the deposit is off by the ratio of the surface radius to the
build radius, < 5% on the thesis ring).

Metrics (``deposition.json``) over the damaged area (scan deeper than
``min_damage_depth_mm`` below the nominal surface): filled fractions,
under/over-fill volumes, error RMS, deposited / needed volume overall and per
layer (what layer k's clads added over the volume between ``max(scan,
H[k-1])`` and ``H[k]`` on the damaged area), and the area clad where the part
was sound.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lmdrepair.errors import InputError, ParameterError
from lmdrepair.geometry.coords import ProcessingSystem, Unwrapping
from lmdrepair.io.safeload import load_json_mapping

TOLERANCE_MM = 0.25
SOUND_DEPOSIT_MM = 0.05   # deposit thicker than this on sound metal counts as "clad where sound"


@dataclass(frozen=True)
class CladSetup:
    """What the simulation needs from plan.json."""

    unwrapping: Unwrapping
    build_target_h: float        # h of the planned top surface (nominal + allowance)
    nominal_h: float             # h of the sound surface
    allowance_mm: float
    width_mm: float
    nominal_speed_mm_s: float
    layer_bottom: np.ndarray     # (K,) h of each layer's bottom plane
    layer_top: np.ndarray
    layer_pitch_mm: np.ndarray
    layer_thickness_mm: float
    min_damage_depth_mm: float
    config: object


def read_plan_setup(plan_json: Path) -> CladSetup:
    """Parameters, unwrapping and layers of a ``plan.json`` written by ``lmdrepair plan``."""
    from lmdrepair.plan.config import make_config

    plan_json = Path(plan_json)
    if not plan_json.is_file():
        raise InputError(f"{plan_json}: no such plan.json (give --plan)")
    data = load_json_mapping(plan_json, "plan.json")
    try:
        cfg = make_config(data["parameters"], str(plan_json))
        build = float(data.get("build_radius_mm", data.get("build_height_mm")))
        layers = data["per_layer"]
        seam = math.radians(float(data.get("seam_deg", 0.0)))
        thickness = float(data["layer_thickness_mm"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{plan_json}: not a plan.json of lmdrepair plan ({exc})") from None
    if not layers:
        raise InputError(f"{plan_json}: no layers")
    side = 1 if cfg.surface_side.value == "external" else -1
    system = cfg.processing_system
    r_ref = 1.0 if system is ProcessingSystem.CART else abs(build)
    unwrapping = Unwrapping(system, r_ref, seam, side)
    allowance = float(cfg.machining_allowance_mm)
    nominal = float(data.get("nominal_radius_mm", data.get("nominal_height_mm", build - side * allowance)))
    return CladSetup(unwrapping, side * build, side * nominal, allowance, cfg.clad_width_mm,
                     cfg.speed_nominal_mm_s, np.array([lay["bottom_mm"] for lay in layers], float),
                     np.array([lay["top_mm"] for lay in layers], float),
                     np.array([lay["pitch_mm"] for lay in layers], float), thickness,
                     float(cfg.min_damage_depth_mm), cfg)


@dataclass
class HeightField:
    """Unwrapped height grid; rows = v, columns = u; NaN off the scanned surface."""

    origin_uv: np.ndarray
    res_mm: float
    h: np.ndarray
    period_px: int | None

    def pixels(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest pixel (row, col) of ``(N, 2)`` points, and whether it is on the grid."""
        p = np.rint((uv - self.origin_uv) / self.res_mm).astype(np.int64)
        rows, cols = self.h.shape
        if self.period_px is not None:
            p[:, 0] = np.mod(p[:, 0], self.period_px)
        ok = (p[:, 0] >= 0) & (p[:, 0] < cols) & (p[:, 1] >= 0) & (p[:, 1] < rows)
        return np.clip(p[:, 1], 0, rows - 1), np.clip(p[:, 0], 0, cols - 1), ok


def damaged_height_field(points: np.ndarray, setup: CladSetup, res_mm: float | None = None) -> HeightField:
    """The scan as the planner saw it (cleaned, unwrapped, meshed), rasterised."""
    from lmdrepair.plan.clean import clean_point_cloud
    from lmdrepair.plan.contour import DamageField, RegionRaster
    from lmdrepair.plan.planner import mesh_unwrapped

    cfg = setup.config
    xyz, report = clean_point_cloud(points, cfg.outlier_neighbours, cfg.outlier_std_ratio)
    if len(xyz) < 3:
        raise InputError("the cloud has fewer than 3 usable points")
    uvh = setup.unwrapping.forward(xyz)
    v, f, _, full, _ = mesh_unwrapped(uvh, cfg, setup.unwrapping, report.median_spacing_mm,
                                      np.zeros((len(uvh), 1)))
    res = res_mm or min(setup.width_mm / 10.0, 0.5)
    period = 2 * np.pi * setup.unwrapping.r_ref_mm if full else None
    field = DamageField.build(v, f)
    raster = RegionRaster.build(field, v[np.unique(f)], res, period)
    return HeightField(raster.origin_uv, raster.res_mm, raster.h, raster.period_px)


@dataclass(frozen=True)
class Deposition:
    """Result of a simulated repair: the final height field and the metrics (deposition.json)."""

    initial: HeightField
    final: np.ndarray
    metrics: dict


def simulate_cladding(points: np.ndarray, toolpaths, setup: CladSetup, tolerance_mm: float = TOLERANCE_MM,
                      res_mm: float | None = None, bead_height_mm: float | None = None) -> Deposition:
    """Deposit every clad of ``toolpaths`` (a :class:`~lmdrepair.io.toolpaths.ToolpathTable`) on the
    damaged surface ``points`` (``(N, 3)`` mm, part frame); see the module doc."""
    if tolerance_mm <= 0 or not math.isfinite(tolerance_mm):
        raise ParameterError(f"--tolerance-mm must be a positive number, got {tolerance_mm}")
    if bead_height_mm is not None and not (bead_height_mm > 0 and math.isfinite(bead_height_mm)):
        raise ParameterError(f"--bead-height-mm must be a positive number, got {bead_height_mm}")
    hf = damaged_height_field(points, setup, res_mm)
    h0 = hf.h.copy()
    h = hf.h.copy()
    res = hf.res_mm
    w = setup.width_mm
    uvh = setup.unwrapping.forward(toolpaths.xyz)
    _check_on_grid(hf, uvh, 2 * w + 5.0, setup.build_target_h)
    n_layers = len(setup.layer_top)
    ys = np.arange(-0.5 * w + 0.25 * res, 0.5 * w, 0.5 * res)
    dy = ys[1] - ys[0] if len(ys) > 1 else w
    ptr = toolpaths.ptr
    order_layer = toolpaths.layer[ptr[:-1]]
    known = np.isfinite(h0)
    by_layer = np.zeros(n_layers)     # volume each layer's clads added, mm^3
    level = float(h[known].sum())
    bad = (order_layer < 1) | (order_layer > n_layers)
    if bad.any():
        raise InputError(f"toolpaths: layer {int(order_layer[bad][0])} is not a layer of the plan (1..{n_layers})")
    on_scan = 0
    for i in range(toolpaths.n_paths):
        k = int(order_layer[i])
        on_scan += _lay_bead(h, hf, uvh[ptr[i]:ptr[i + 1], :2], toolpaths.speed_mm_s[ptr[i]:ptr[i + 1]], setup, k,
                             ys, dy, bead_height_mm)
        if i + 1 == toolpaths.n_paths or order_layer[i + 1] != k:
            now = float(h[known].sum())
            by_layer[k - 1] += (now - level) * res ** 2
            level = now
    if on_scan == 0:
        raise InputError("no clad of the tool-paths lies on the scanned surface: is the cloud the one the plan "
                         "was made from?")
    metrics = _metrics(h0, h, hf, setup, tolerance_mm, toolpaths, by_layer)
    return Deposition(hf, h, metrics)


def _check_on_grid(hf: HeightField, uvh: np.ndarray, margin_mm: float, top_h: float) -> None:
    """Refuse processing points farther than ``margin_mm`` off the scanned surface's extent, or below
    its lowest point or above the build target by more than that: a clad there cannot be deposited
    on this scan, and its bead would be rasterised over all the way."""
    h_lo, h_hi = float(np.nanmin(hf.h)) - margin_mm, top_h + margin_mm
    bad_h = ~((uvh[:, 2] >= h_lo) & (uvh[:, 2] <= h_hi))
    if bad_h.any():
        i = int(np.flatnonzero(bad_h)[0])
        bottom = h_lo + margin_mm
        where = (f"outside the scan's {bottom:.1f}..{top_h:.1f} mm (damage bottom .. build target)"
                 if bottom <= top_h else
                 f"and the scan's damage bottom, {bottom:.1f} mm, lies above the plan's build target {top_h:.1f} mm")
        raise InputError(f"toolpaths: row {i + 2}: processing point at height {uvh[i, 2]:.1f} mm, {where}: "
                         "is the cloud the one the plan was made from?")
    uv = uvh[:, :2]
    lo = hf.origin_uv - margin_mm
    hi = hf.origin_uv + np.array(hf.h.shape[::-1]) * hf.res_mm + margin_mm
    inside = (uv >= lo) & (uv <= hi)
    off = ~inside[:, 1] if hf.period_px is not None else ~inside.all(axis=1)   # round the turn every u is on it
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise InputError(f"toolpaths: row {i + 2}: processing point (u, v) = ({uv[i, 0]:.1f}, {uv[i, 1]:.1f}) mm lies "
                         f"off the scanned surface (u {lo[0] + margin_mm:.1f}..{hi[0] - margin_mm:.1f}, v "
                         f"{lo[1] + margin_mm:.1f}..{hi[1] - margin_mm:.1f} mm): is the cloud the one the plan was "
                         "made from?")


def _lay_bead(h: np.ndarray, hf: HeightField, uv: np.ndarray, speed_pts: np.ndarray, setup: CladSetup, k: int,
              ys: np.ndarray, dy: float, bead_height_mm: float | None) -> int:
    """Deposit one clad (polyline ``uv`` (n, 2), point speeds) on the height field ``h`` in place;
    returns how many cross-section samples fell on the scan."""
    res, w = hf.res_mm, setup.width_mm
    ds = 0.5 * res
    if hf.period_px is not None:  # keep a ring pass continuous in u across the seam
        period = hf.period_px * res
        du = np.diff(uv[:, 0])
        uv = uv.copy()
        uv[1:, 0] = uv[0, 0] + np.cumsum((du + 0.5 * period) % period - 0.5 * period)
    seg = np.linalg.norm(np.diff(uv, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = cum[-1]
    if length <= 0:
        return 0
    s = np.arange(0.0, length + 1e-9, ds)
    px = np.interp(s, cum, uv[:, 0])
    py = np.interp(s, cum, uv[:, 1])
    speed = np.interp(s, cum, speed_pts)
    j = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = np.diff(uv, axis=0)[j] / np.where(seg[j] > 0, seg[j], 1.0)[:, None]
    nrm = np.column_stack([-t[:, 1], t[:, 0]])
    area_nom = setup.layer_thickness_mm * setup.layer_pitch_mm[k - 1]
    if bead_height_mm is not None:
        area_nom = 2.0 / 3.0 * bead_height_mm * w
    area = area_nom * setup.nominal_speed_mm_s / speed          # (S,)
    peak = 1.5 * area / w
    kq = 4.0 * peak / w ** 2
    samples = np.stack([px, py], axis=1)[:, None, :] + ys[None, :, None] * nrm[:, None, :]  # (S, Y, 2)
    rr, cc, ok = hf.pixels(samples.reshape(-1, 2))
    hs = h[rr, cc].reshape(len(s), len(ys))
    valid = ok.reshape(len(s), len(ys)) & np.isfinite(hs)
    if not valid.any():
        return 0
    base = np.where(valid, hs + kq[:, None] * ys[None, :] ** 2, np.inf)
    lo = base.min(axis=1)
    lo = np.where(np.isfinite(lo), lo, 0.0)
    hi = lo + peak + area / w + 1.0
    for _ in range(40):
        c = 0.5 * (lo + hi)
        fill = np.where(valid, np.clip(c[:, None] - base, 0.0, None), 0.0).sum(axis=1) * dy
        big = fill > area
        hi = np.where(big, c, hi)
        lo = np.where(big, lo, c)
    c = 0.5 * (lo + hi)
    top = c[:, None] - kq[:, None] * ys[None, :] ** 2
    new = np.where(valid, np.maximum(hs, top), np.nan)
    sel = valid.ravel()
    np.maximum.at(h, (rr[sel], cc[sel]), new.ravel()[sel])
    return int(sel.sum())


def _metrics(h0: np.ndarray, h: np.ndarray, hf: HeightField, setup: CladSetup, tol: float, toolpaths,
             by_layer: np.ndarray) -> dict:
    px_area = hf.res_mm ** 2
    known = np.isfinite(h0)
    damaged = known & (h0 < setup.nominal_h - setup.min_damage_depth_mm)
    if not damaged.any():
        raise InputError("the scan has no damage deeper than min_damage_depth_mm below the plan's target")
    fin = h[damaged]
    err = fin - setup.build_target_h
    deposit = np.where(known, h - h0, 0.0)
    needed = np.clip(setup.build_target_h - h0[damaged], 0.0, None)
    per_layer = []
    for k, (lo, hi) in enumerate(zip(setup.layer_bottom, setup.layer_top), start=1):
        lo_s = np.maximum(h0, lo)
        dep_k = float(by_layer[k - 1])       # what this layer's clads added
        need_k = np.clip(min(hi, setup.build_target_h) - lo_s[damaged], 0.0, None).sum() * px_area
        per_layer.append({"layer": k, "deposited_mm3": round(float(dep_k), 3), "needed_mm3": round(float(need_k), 3),
                          "ratio": round(float(dep_k / need_k), 4) if need_k > 0 else None})
    dep_total = float(deposit[known].sum() * px_area)
    need_total = float(needed.sum() * px_area)
    sound = known & ~damaged
    stock = fin - setup.nominal_h
    out = {
        "damaged_area_mm2": round(float(damaged.sum() * px_area), 3),
        "tolerance_mm": tol,
        "filled_fraction": round(float((err >= -tol).mean()), 5),
        "filled_to_target_fraction": round(float((fin >= setup.nominal_h).mean()), 5),
        "within_tolerance_fraction": round(float((np.abs(err) <= tol).mean()), 5),
        "underfill_volume_mm3": round(float(np.clip(-err, 0, None).sum() * px_area), 3),
        "overfill_volume_mm3": round(float(np.clip(h[known] - setup.build_target_h, 0, None).sum() * px_area), 3),
        "max_underfill_mm": round(float(max(0.0, -err.min())), 4),
        "rms_error_mm": round(float(np.sqrt(np.mean(err ** 2))), 4),
        "deposited_volume_mm3": round(dep_total, 3),
        "needed_volume_mm3": round(need_total, 3),
        "volume_ratio": round(dep_total / need_total, 4) if need_total > 0 else None,
        "max_layer_volume_ratio": max((lay["ratio"] for lay in per_layer if lay["ratio"] is not None), default=None),
        "sound_area_clad_mm2": round(float((sound & (deposit > SOUND_DEPOSIT_MM)).sum() * px_area), 3),
        "machining_allowance_mm": setup.allowance_mm,
        "stock_left_mm": {"min": round(float(stock.min()), 4), "mean": round(float(stock.mean()), 4),
                          "max": round(float(stock.max()), 4)},
        "per_layer": per_layer,
        "clads": int(toolpaths.n_paths),
        "grid_mm": round(hf.res_mm, 6),
        "grid_shape": list(h.shape),
        "model": "parabolic bead (Nenadl et al. 2014), valley-filling overlap (Ocelik et al. 2014), "
                 "area = t * pitch * v_nom / v",
    }
    return out


def heatmap_png(dep: Deposition, setup: CladSetup, range_mm: float = 1.0) -> bytes:
    """Final error (final - build target, mm) on the unwrapped map: blue under, red over, grey off-scan;
    rows = v upward, columns = u."""
    import cv2

    err = dep.final - setup.build_target_h
    x = np.clip(err / range_mm, -1.0, 1.0)
    rgb = np.empty(err.shape + (3,))
    neg = np.clip(-x, 0, 1)
    pos = np.clip(x, 0, 1)
    rgb[..., 0] = 1.0 - neg          # R
    rgb[..., 1] = 1.0 - np.maximum(neg, pos)
    rgb[..., 2] = 1.0 - pos          # B
    rgb[~np.isfinite(err)] = 0.6
    img = (np.flipud(rgb) * 255).round().astype(np.uint8)
    scale = max(1, min(600 // max(img.shape[0], 1), 2400 // max(img.shape[1], 1)))
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    ok, buf = cv2.imencode(".png", img[:, :, ::-1])
    return buf.tobytes()


def surface_ply(dep: Deposition, setup: CladSetup, max_vertices: int = 1_000_000) -> bytes:
    """The final surface as a triangle mesh in the part frame (grid decimated to ``max_vertices``)."""
    from lmdrepair.io.mesh import mesh_ply_bytes

    h = dep.final
    step = max(1, int(math.ceil(math.sqrt(h.size / max_vertices))))
    sub = h[::step, ::step]
    rows, cols = sub.shape
    jj, ii = np.meshgrid(np.arange(cols) * step, np.arange(rows) * step)
    uv = dep.initial.origin_uv + dep.initial.res_mm * np.column_stack([jj.ravel(), ii.ravel()])
    ok = np.isfinite(sub.ravel())
    idx = np.full(sub.size, -1, np.int64)
    idx[ok] = np.arange(ok.sum())
    g = idx.reshape(rows, cols)
    a, b, c, d = g[:-1, :-1], g[:-1, 1:], g[1:, :-1], g[1:, 1:]
    quad = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
    faces = np.concatenate([np.column_stack([a[quad], b[quad], d[quad]]),
                            np.column_stack([a[quad], d[quad], c[quad]])])
    xyz = setup.unwrapping.inverse(np.column_stack([uv[ok], sub.ravel()[ok]]))
    return mesh_ply_bytes(xyz, faces, comment="lmdrepair sim clad: final surface; part frame")


def run_clad(toolpaths_csv: Path, cloud: Path, out: Path, plan_json: Path | None = None,
             tolerance_mm: float = TOLERANCE_MM, res_mm: float | None = None,
             bead_height_mm: float | None = None, speed_unit: str | None = None) -> Deposition:
    """``lmdrepair sim clad``: read, simulate, write deposition.json, error_map.png, final_surface.ply.

    ``speed_unit`` (``cm/min`` / ``mm/sec``): deposit at the speeds a robot program written in that unit runs
    (whole numbers of it, :func:`lmdrepair.robot.cell.programmed_speeds_mm_s`); None: the planned speeds."""
    from lmdrepair.io.atomic import atomic_output_dir, check_output_dir
    from lmdrepair.io.pointcloud import read_point_cloud
    from lmdrepair.io.toolpaths import read_toolpaths_csv
    from lmdrepair.robot.cell import SPEED_UNIT_MM_S, programmed_speeds_mm_s

    if speed_unit is not None and speed_unit not in SPEED_UNIT_MM_S:
        raise ParameterError(f"--speed-unit must be one of {', '.join(SPEED_UNIT_MM_S)}, got {speed_unit!r}")
    check_output_dir(out)
    toolpaths_csv = Path(toolpaths_csv)
    plan_json = Path(plan_json) if plan_json is not None else toolpaths_csv.parent / "plan.json"
    setup = read_plan_setup(plan_json)
    table = read_toolpaths_csv(toolpaths_csv)
    points = read_point_cloud(cloud)
    if res_mm is not None and not (res_mm > 0 and math.isfinite(res_mm)):
        raise ParameterError(f"--grid-mm must be a positive number, got {res_mm}")
    if speed_unit is not None:
        table = replace(table, speed_mm_s=programmed_speeds_mm_s(table.speed_mm_s, speed_unit))
    dep = simulate_cladding(points, table, setup, tolerance_mm, res_mm, bead_height_mm)
    if speed_unit is not None:
        dep.metrics["speeds"] = f"as programmed in whole {speed_unit}"
    png = heatmap_png(dep, setup)
    ply = surface_ply(dep, setup)
    with atomic_output_dir(out) as stage:
        (stage / "deposition.json").write_text(json.dumps(dep.metrics, indent=2) + "\n", encoding="utf-8")
        (stage / "error_map.png").write_bytes(png)
        (stage / "final_surface.ply").write_bytes(ply)
    return dep


__all__ = ["CladSetup", "Deposition", "read_plan_setup", "run_clad", "simulate_cladding"]
