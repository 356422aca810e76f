"""End-to-end runs that wire the stages together (no stage logic lives here)."""

from __future__ import annotations

import json
from pathlib import Path

from lmdrepair.io.atomic import atomic_write_text
from lmdrepair.io.pointcloud import write_point_cloud
from lmdrepair.plan.config import load_config
from lmdrepair.plan.presets import preset_config_path, sample_cloud
from lmdrepair.plan.run import run_plan


def run_demo(out: Path, seed: int = 0) -> None:
    """The demo on embedded virtual cases.

    1. ``out/``: the thesis ring replica (9,125-point scan) planned with the
       ring case's Table 4.3 parameters: tool-paths, plan.json, layers, figures.
    2. ``out/virtual_cell/``: the virtual cell's small part scanned by the
       simulated ToF sensor over its ground-truth defect box, then planned;
       ``scan_vs_truth.json`` compares the scanned cavity with the truth.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cloud = out / "ring_cloud.pcd"
    write_point_cloud(cloud, sample_cloud("ring", seed=seed))
    run_plan(cloud, out, load_config(preset_config_path("ring")))
    _virtual_cell(out / "virtual_cell", seed)


def _virtual_cell(out: Path, seed: int) -> None:
    import numpy as np

    from lmdrepair.sim import Workpiece, preset_part, run_tof_plan, zigzag_tof_plan

    part = Workpiece(preset_part("small"))
    truth = part.ground_truth()
    box = truth["defects"][0]["bbox_rtz"]
    margin_mm = 3.0
    dtheta = np.degrees(margin_mm / truth["part"]["radius_mm"])
    plan = zigzag_tof_plan(part, box["theta_min_deg"] - dtheta, box["theta_max_deg"] + dtheta,
                           box["z_min_mm"] - margin_mm, box["z_max_mm"] + margin_mm, step_mm=1.0,
                           resolution_deg=1.0)
    readings = run_tof_plan(part, plan, seed=seed)
    points = readings.points_part_frame()
    out.mkdir(parents=True, exist_ok=True)
    write_point_cloud(out / "tof_scan.pcd", points)
    cfg = load_config(overrides=dict(clad_height_mm=0.6, clad_width_mm=3.0, max_pitch_mm=2.2,
                                     clad_orientation_deg=0, path_segment_min_mm=1.0, path_segment_max_mm=3.0))
    result = run_plan(out / "tof_scan.pcd", out / "plan", cfg)
    r = np.hypot(points[:, 0], points[:, 1])
    d = truth["defects"][0]
    summary = {
        "tof_readings": int(len(readings.valid)),
        "valid_readings": int(readings.valid.sum()),
        "scan_points": int(len(points)),
        "truth_max_depth_mm": d["max_depth_mm"],
        "scanned_max_depth_mm": round(float(r.max() - r.min()), 4),
        "planned_building_edge_mm": round(result.building_edge_mm, 4),
        "layers": result.n_layers,
        "processing_paths": result.toolpaths.n_paths,
    }
    atomic_write_text(out / "scan_vs_truth.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "ground_truth.json", json.dumps(truth, indent=2) + "\n")
