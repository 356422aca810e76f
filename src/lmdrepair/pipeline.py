"""End-to-end runs that wire the stages together (no stage logic lives here)."""

from __future__ import annotations

import json
from pathlib import Path

from lmdrepair.errors import LmdError
from lmdrepair.io.atomic import atomic_write_text
from lmdrepair.io.pointcloud import write_point_cloud
from lmdrepair.plan.config import load_config
from lmdrepair.plan.presets import preset_config_path, sample_cloud
from lmdrepair.plan.run import run_plan


def run_demo(out: Path, seed: int = 0) -> None:
    """The demo on embedded virtual cases.

    1. ``out/``: the thesis ring replica (9,125-point scan) planned with the
       ring case's Table 4.3 parameters: tool-paths, plan.json, layers, figures.
    2. ``out/virtual_cell/``: the virtual cell's small part (four kinds of
       damage): its unwrapped surface map, the wear model's localized regions
       (``defects.json`` + PNG), and for every repairable partial region a
       simulated ToF zigzag scan over it and its repair plan
       (``region_<k>/``); ``scan_vs_truth.json`` compares the localization
       and the scanned cavities with the exact ground truth.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cloud = out / "ring_cloud.pcd"
    write_point_cloud(cloud, sample_cloud("ring", seed=seed))
    run_plan(cloud, out, load_config(preset_config_path("ring")))
    _virtual_cell(out / "virtual_cell", seed)


def _virtual_cell(out: Path, seed: int, model: str = "wear") -> None:
    import cv2
    import numpy as np

    from lmdrepair.detect import registry
    from lmdrepair.inspect.localize import defects_document, localize_map, write_localization
    from lmdrepair.inspect.spatial_map import SpatialMap
    from lmdrepair.io.atomic import atomic_write_bytes
    from lmdrepair.sim import Workpiece, preset_part, render_surface_map, run_tof_plan, zigzag_tof_plan
    from lmdrepair.sim.accuracy import match_localized

    part = Workpiece(preset_part("small"))
    truth = part.ground_truth()
    out.mkdir(parents=True, exist_ok=True)
    # 1. the unwrapped surface map at the thesis's linear mapping ratio, and its spatial map
    m = render_surface_map(part, 6.08, seed=seed, vary=True)
    smap = SpatialMap(m.px_per_mm, m.radius_mm, m.theta0_deg, m.z0_mm, m.image.shape[1], m.image.shape[0])
    atomic_write_bytes(out / "surface_map.png", cv2.imencode(".png", m.image)[1].tobytes())
    atomic_write_text(out / "spatial_map.json", json.dumps(smap.to_json(), indent=1) + "\n")
    # 2. damage model on the whole map → regions in (r, theta, z)
    det = registry.load(model)
    img = cv2.cvtColor(m.image, cv2.COLOR_GRAY2BGR) if m.image.ndim == 2 else m.image
    dets, defects = localize_map(img, smap, det)
    doc = defects_document(defects, smap, model, det.conf, str(out / "surface_map.png"))
    write_localization(out / "defects.json", img, dets, defects, doc, det.names)
    matches = match_localized(defects, truth)
    # 3.-4. every repairable partial region: ToF zigzag over it (+ margin), then its repair plan
    targets = [d for d in defects if d.repairable and not d.full_circumference]
    if not targets:
        raise LmdError(f"virtual cell: model {model} localized no repairable region on the demo part")
    cfg = load_config(overrides=dict(clad_height_mm=0.6, clad_width_mm=3.0, max_pitch_mm=2.2,
                                     clad_orientation_deg=0, path_segment_min_mm=1.0, path_segment_max_mm=3.0))
    margin_mm = 3.0
    dtheta = np.degrees(margin_mm / smap.radius_mm)
    repairs = []
    for target in targets:
        folder = out / f"region_{target.index}"
        folder.mkdir(parents=True, exist_ok=True)
        plan = zigzag_tof_plan(part, (target.theta_min_deg - dtheta) % 360.0,
                               (target.theta_max_deg + dtheta) % 360.0, max(target.z_min_mm - margin_mm, 0.0),
                               min(target.z_max_mm + margin_mm, part.length_mm), step_mm=1.0, resolution_deg=1.0)
        readings = run_tof_plan(part, plan, seed=seed)
        points = readings.points_part_frame()
        write_point_cloud(folder / "tof_scan.pcd", points)
        result = run_plan(folder / "tof_scan.pcd", folder / "plan", cfg)
        r = np.hypot(points[:, 0], points[:, 1])
        hit = next((row for row in matches if row["index"] == target.index and row["found"]), None)
        repairs.append({
            "region": target.index, "truth_id": None if hit is None else hit["id"],
            "kind": None if hit is None else hit["kind"],
            "tof_readings": int(len(readings.valid)), "valid_readings": int(readings.valid.sum()),
            "truth_max_depth_mm": None if hit is None else truth["defects"][hit["id"]]["max_depth_mm"],
            "scanned_max_depth_mm": round(float(r.max() - r.min()), 4),
            "planned_building_edge_mm": round(result.building_edge_mm, 4),
            "layers": result.n_layers, "processing_paths": result.toolpaths.n_paths,
        })
    summary = {
        "localized_regions": len(defects),
        "truth_defects": len(truth["defects"]),
        "truth_found": sum(row["found"] for row in matches),
        "localization": matches,
        "repairs": repairs,
    }
    atomic_write_text(out / "scan_vs_truth.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "ground_truth.json", json.dumps(truth, indent=2) + "\n")
    _print_localization(matches, {t.index for t in targets}, out)


def _print_localization(matches: list[dict], scanned: set[int], out: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"virtual cell: localization vs ground truth -> {out}")
    for col in ("true defect", "found", "box IoU", "centre error (mm)", "scanned + planned"):
        t.add_column(col)
    for row in matches:
        err = f"{row['centre_error_mm']:.2f}" if row.get("centre_error_mm") is not None else "–"
        t.add_row(f"{row['id']} {row['kind']}", "yes" if row["found"] else "no", f"{row['iou']:.2f}", err,
                  "yes" if row["index"] in scanned and row["found"] else "")
    Console(stderr=True).print(t)
