"""The repair planner: point cloud -> layered clad tool-paths with robot poses.

``plan_repair`` wires the stage modules together (clean -> unwrap -> mesh ->
layers -> clad parameters -> clipper paths -> interpolation -> poses) and
returns a :class:`RepairPlan`; it does no file I/O (see ``export``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from lmdrepair.errors import InputError, ParameterError
from lmdrepair.geometry.coords import ProcessingSystem, Unwrapping, cartesian_to_cylindrical, \
    cartesian_to_spherical, largest_gap_seam
from lmdrepair.plan.clad import CladParameters, clad_parameters, cladding_edge, clipper_offsets, \
    layer_orientation_deg
from lmdrepair.plan.clean import CleanReport, clean_point_cloud
from lmdrepair.plan.config import RepairConfig, SurfaceSide
from lmdrepair.plan.contour import DamageField, RegionRaster, bead_coverage, contour_paths, fill_clads
from lmdrepair.plan.interpolate import path_tangents, point_codes, resample_paths
from lmdrepair.plan.layers import LayerSurface, layer_count, mesh_edges, slice_layer
from lmdrepair.plan.mesh import auto_edge_limit, delaunay_uv, prune_long_edges
from lmdrepair.plan.paths import PathSet, intersect_clippers
from lmdrepair.plan.poses import processing_speed, tool_poses

Progress = Callable[[str, float], None]
"""``progress(stage_description, fraction_done)``"""


@dataclass(frozen=True)
class LayerPlan:
    """Clad parameters and path counts of one layer."""

    index: int
    clad: CladParameters
    shifted: bool
    clipper_offsets_mm: np.ndarray
    raw_points: int
    paths: int
    points: int
    contour_paths: int = 0
    bead_coverage: float = float("nan")
    """fraction of the layer region within half a clad width of a path"""


@dataclass(frozen=True)
class Toolpaths:
    """Processing points of all layers, path after path, in cladding order.

    Per point ``(M,)`` / ``(M, 3)`` arrays; ``ptr`` ``(P + 1,)`` delimits paths.
    """

    layer: np.ndarray
    point_code: np.ndarray
    depth_mm: np.ndarray
    uvh: np.ndarray
    xyz: np.ndarray
    wpr_deg: np.ndarray
    j1_deg: np.ndarray
    speed_mm_s: np.ndarray
    normals: np.ndarray
    tilt_deg: np.ndarray
    clamped: np.ndarray
    ptr: np.ndarray

    @property
    def n_paths(self) -> int:
        return len(self.ptr) - 1

    @property
    def n_points(self) -> int:
        return len(self.layer)


@dataclass(frozen=True)
class RepairPlan:
    """Everything the planner computed; ``export`` turns it into files."""

    config: RepairConfig
    clean: CleanReport
    unwrapping: Unwrapping
    build_target_mm: float
    building_edge_mm: float
    layer_thickness_mm: float
    cloud_xyz: np.ndarray
    mesh_vertices: np.ndarray       # (N, 3) u, v, h (with seam copies on a full ring)
    mesh_faces: np.ndarray
    mesh_edge_limit_mm: float
    full_circumference: bool
    clad: CladParameters            # from the original mesh (thesis 4.3.2)
    layers: list[LayerSurface]
    layer_plans: list[LayerPlan]
    toolpaths: Toolpaths
    raw_path_points: int
    planning_time_s: float

    @property
    def n_layers(self) -> int:
        return len(self.layers)

    def estimated_cycle(self) -> tuple[float, float]:
        """(cycle time s, travel length m): cladding at the point speeds plus
        straight laser-off transitions at the transition speed (part frame)."""
        tp = self.toolpaths
        if tp.n_points == 0:
            return 0.0, 0.0
        seg = np.linalg.norm(np.diff(tp.xyz, axis=0), axis=1)
        v = 0.5 * (tp.speed_mm_s[1:] + tp.speed_mm_s[:-1])
        inside = np.ones(len(seg), bool)
        inside[tp.ptr[1:-1] - 1] = False       # segment from a path end to the next start
        clad_t = float((seg[inside] / v[inside]).sum())
        move = float(seg[~inside].sum())
        t = clad_t + move / self.config.transition_speed_mm_s
        return t, float(seg.sum()) / 1000.0


def _unwrapping(xyz: np.ndarray, cfg: RepairConfig) -> tuple[Unwrapping, float]:
    """Unwrapping and the build target (radius or height, mm) for a cleaned cloud."""
    side = 1 if cfg.surface_side is SurfaceSide.external else -1
    system = cfg.processing_system
    if system is ProcessingSystem.CART:
        radial, theta = xyz[:, 2], None
    elif system is ProcessingSystem.CYL:
        rtz = cartesian_to_cylindrical(xyz)
        radial, theta = rtz[:, 0], rtz[:, 1]
    else:
        rtp = cartesian_to_spherical(xyz)
        radial, theta = rtp[:, 0], rtp[:, 1]
    what = "height" if system is ProcessingSystem.CART else "radius"
    if cfg.build_target_mm == "max":
        target = float(radial.max() if side > 0 else radial.min())
    else:
        target = float(cfg.build_target_mm)
        deepest = float(radial.min() if side > 0 else radial.max())
        if (side > 0 and target <= deepest) or (side < 0 and target >= deepest):
            rel = "below" if side > 0 else "above"
            raise ParameterError(
                f"build_target_mm: reference {what} {target:g} mm lies {rel} the damage "
                f"(deepest point {deepest:.3f} mm) for an {cfg.surface_side.value} repair")
    if system is not ProcessingSystem.CART and target <= 0:
        raise ParameterError(f"build_target_mm: build radius {target:g} mm must be positive")
    theta0 = largest_gap_seam(theta)[0] if theta is not None else 0.0
    return Unwrapping(system, r_ref_mm=abs(target) if system is not ProcessingSystem.CART else 1.0,
                      theta0_rad=theta0, side=side), target


# Median Delaunay edge over median nearest-neighbour distance: about 2.2 for
# uniform random points, 2.4 for the 5.9 x 2.5 mm ring scan grid.
EDGE_PER_SPACING = 2.3


def _mesh(uvh: np.ndarray, cfg: RepairConfig, unwrapping: Unwrapping, spacing_mm: float
          ) -> tuple[np.ndarray, np.ndarray, float, bool, DamageField]:
    """Triangulate the unwrapped cloud; close the seam of a full-circumference scan.

    A scan is taken as a full ring when the angular gap at the seam is no
    wider than the longest edge the mesh keeps; then the first points are
    repeated one turn on so the mesh closes over the seam.
    """
    n_cloud = len(uvh)
    if unwrapping.system is not ProcessingSystem.CART:
        circumference = 2 * np.pi * unwrapping.r_ref_mm
        u = uvh[:, 0] * unwrapping.side
        gap = circumference - (u.max() - u.min())
        expected_limit = cfg.mesh_max_edge_mm or cfg.mesh_edge_factor * EDGE_PER_SPACING * spacing_mm
        if gap <= expected_limit:
            pad = uvh[u < u.min() + 0.5 * gap].copy()
            pad[:, 0] += unwrapping.side * circumference
            uvh = np.concatenate([uvh, pad])
    faces = delaunay_uv(uvh[:, :2])
    limit = cfg.mesh_max_edge_mm or auto_edge_limit(uvh[:, :2], faces, cfg.mesh_edge_factor)
    faces = faces[prune_long_edges(uvh[:, :2], faces, limit)]
    if len(faces) == 0:
        raise InputError(f"no mesh triangle has all edges under {limit:.3g} mm: the cloud is too sparse "
                         f"(set mesh_max_edge_mm)")
    seam = faces >= n_cloud
    full = bool((seam.any(axis=1) & ~seam.all(axis=1)).any())
    return uvh, faces, limit, full, DamageField.build(uvh, faces)


def plan_repair(points: np.ndarray, config: RepairConfig, progress: Progress | None = None) -> RepairPlan:
    """Plan the repair of the damage captured by ``points`` (``(N, 3)`` mm, part frame).

    Raises:
        InputError: no usable points, collinear points, no damage below the target.
        ParameterError: contradictory parameters (e.g. reference radius below the damage).
    """
    t_start = time.perf_counter()
    cfg = config
    report = progress or (lambda stage, frac: None)
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"expected (N, 3) points, got shape {pts.shape}")
    report("cleaning", 0.0)
    xyz, clean = clean_point_cloud(pts, cfg.outlier_neighbours, cfg.outlier_std_ratio)
    if len(xyz) == 0:
        raise InputError("no finite points in the cloud (all rows are NaN/inf)")
    if len(xyz) < 3:
        raise InputError(f"need at least 3 distinct finite points, got {len(xyz)}")
    unwrapping, target = _unwrapping(xyz, cfg)
    uvh = unwrapping.forward(xyz)
    h_target = unwrapping.side * target
    h_min = float(uvh[:, 2].min())
    edge = h_target - h_min
    if edge < cfg.min_build_height_mm:
        raise InputError(f"no damage below the build target: the cloud lies within {max(edge, 0):.3g} mm of "
                         f"{target:g} mm (min_build_height_mm = {cfg.min_build_height_mm:g})")
    report("meshing", 0.05)
    mesh_v, mesh_f, limit, full, field = _mesh(uvh, cfg, unwrapping, clean.median_spacing_mm)
    n_layers, thickness = layer_count(edge, cfg.clad_height_mm)
    levels = h_min + thickness * np.arange(n_layers + 1)
    levels[-1] = h_target
    used = np.unique(mesh_f)
    s0, s1 = cladding_edge(mesh_v[used], cfg.clad_orientation_deg)
    clad = clad_parameters(s0, s1 - s0, cfg.max_pitch_mm, cfg.clad_width_mm, cfg.clad_orientation_deg)

    period = 2 * np.pi * unwrapping.r_ref_mm if full else None
    raster = RegionRaster.build(field, mesh_v[used], min(cfg.clad_width_mm / 12, cfg.max_pitch_mm / 6), period)

    layers: list[LayerSurface] = []
    plans: list[LayerPlan] = []
    chunks = []
    raw_total = 0
    edges = mesh_edges(mesh_f, len(mesh_v))
    for k in range(1, n_layers + 1):
        report(f"layer {k}/{n_layers}", 0.1 + 0.85 * (k - 1) / n_layers)
        lo, hi = float(levels[k - 1]), float(levels[k])
        layer = slice_layer(mesh_v, mesh_f, edges, lo, hi, k)
        layers.append(layer)
        plan_k, paths = _plan_layer(layer, cfg, field, raster)
        plans.append(plan_k)
        raw_total += plan_k.raw_points
        if paths.n_paths:
            chunks.append((k, layer, paths))
    report("robot poses", 0.95)
    toolpaths = _toolpaths(chunks, unwrapping, cfg, thickness)
    report("done", 1.0)
    return RepairPlan(cfg, clean, unwrapping, target, edge, thickness, xyz, mesh_v, mesh_f, limit, full, clad,
                      layers, plans, toolpaths, raw_total, time.perf_counter() - t_start)


def _plan_layer(layer: LayerSurface, cfg: RepairConfig, field: DamageField, raster: RegionRaster
                ) -> tuple[LayerPlan, PathSet]:
    """Clad parameters and resampled paths of one layer: contour, clipper clads, gap fills."""
    k, lo, hi, width = layer.index, layer.bottom_mm, layer.top_mm, cfg.clad_width_mm
    alpha = layer_orientation_deg(cfg.clad_orientation_deg, k, cfg.cross_hatching)
    if len(layer.faces) == 0:
        empty = clad_parameters(0.0, 0.0, cfg.max_pitch_mm, width, alpha)
        return LayerPlan(k, empty, False, np.empty(0), 0, 0, 0), PathSet.empty()
    ls0, ls1 = cladding_edge(layer.vertices, alpha)
    clad = clad_parameters(ls0, ls1 - ls0, cfg.max_pitch_mm, width, alpha)
    shifted = cfg.layer_offset == 0.5 and k % 2 == 0
    offsets = clipper_offsets(clad, shifted)
    raw = intersect_clippers(layer.vertices, layer.faces, layer.vertex_normals, alpha, offsets)
    hatch, _ = resample_paths(raw, cfg.path_segment_max_mm, cfg.min_clad_length_mm)
    contour = PathSet.empty()
    if cfg.contour_clads:
        contour, _ = resample_paths(contour_paths(field, raster, lo, hi, width),
                                    cfg.path_segment_max_mm, cfg.min_clad_length_mm)
        if contour.n_paths:  # back onto the substrate after linear resampling
            h, n = field.substrate(contour.points[:, :2], lo)
            contour = replace(contour, points=np.column_stack([contour.points[:, :2], h]), normals=n)
            contour = contour.drop_points(~np.isfinite(h))
    paths = PathSet.concat(contour, hatch)
    raw_fill = fill_clads(raster, hi, paths.polylines_uv(), width, alpha, layer.vertices, layer.faces,
                          layer.vertex_normals)
    # a gap fill may be shorter than min_clad_length_mm, down to half a clad width
    fill, _ = resample_paths(raw_fill, cfg.path_segment_max_mm, min(cfg.min_clad_length_mm, 0.5 * width))
    paths = PathSet.concat(paths, fill)
    coverage = bead_coverage(raster, hi, paths.polylines_uv(), width)
    plan = LayerPlan(k, clad, shifted, offsets, len(raw.points) + len(raw_fill.points), paths.n_paths,
                     len(paths.points), contour.n_paths, coverage)
    return plan, paths


def _toolpaths(chunks: list[tuple[int, LayerSurface, PathSet]], unwrapping: Unwrapping, cfg: RepairConfig,
               thickness: float) -> Toolpaths:
    if not chunks:
        raise InputError("no clad path survived: every path is shorter than min_clad_length_mm "
                         f"({cfg.min_clad_length_mm:g} mm) or the damage is narrower than the clipper spacing")
    uvh = np.concatenate([p.points for _, _, p in chunks])
    nrm = np.concatenate([p.normals for _, _, p in chunks])
    tang = np.concatenate([path_tangents(p) for _, _, p in chunks])
    layer = np.concatenate([np.full(len(p.points), k, np.int32) for k, _, p in chunks])
    top = np.concatenate([np.full(len(p.points), lay.top_mm) for _, lay, p in chunks])
    sizes = np.concatenate([np.diff(p.ptr) for _, _, p in chunks])
    ptr = np.concatenate([[0], np.cumsum(sizes)])
    depth = np.clip(top - uvh[:, 2], 0.0, None)
    poses = tool_poses(uvh, nrm, tang, unwrapping, cfg.tilt_limit_deg)
    speed = processing_speed(depth, thickness, cfg.speed_nominal_mm_s, cfg.speed_min_mm_s, cfg.speed_max_mm_s)
    return Toolpaths(layer, point_codes(ptr), depth, uvh, poses.xyz, poses.wpr_deg, poses.j1_deg, speed,
                     poses.normals, poses.tilt_deg, poses.clamped, ptr)


__all__ = ["LayerPlan", "RepairPlan", "Toolpaths", "plan_repair"]
