"""Localization accuracy against the virtual cell's exact ground truth (thesis Table 3.7)."""

from __future__ import annotations

import math

import numpy as np


def _arc_interval(t0: float, t1: float, full: bool, ref_deg: float, R: float) -> tuple[float, float]:
    """Arc-length interval (mm) of the θ range t0 → t1 (deg, may wrap), measured from ``ref_deg``."""
    if full:
        return -math.pi * R, math.pi * R
    span = (t1 - t0) % 360.0
    start = ((t0 - ref_deg + 180.0) % 360.0) - 180.0
    return math.radians(start) * R, math.radians(start + span) * R


def match_localized(defects: list, truth: dict) -> list[dict]:
    """For each true defect, the localized region that overlaps it most on the surface.

    ``defects``: :class:`lmdrepair.inspect.localize.LocalizedDefect` list; ``truth``:
    :meth:`lmdrepair.sim.Workpiece.ground_truth`. Returns per true defect: ``found``
    (box IoU ≥ 0.5 in the unwrapped (arc, z) plane), the region ``index``, the ``iou``,
    the centre error along the arc, along the axis and in total (mm; not meaningful for a
    full-circumference ring along the arc, reported as 0 there); when the truth gives the
    defect's ``visible_region``, the centre error against that region's centre too.
    """
    R = float(truth["part"]["radius_mm"])
    rows = []
    for gt in truth["defects"]:
        b = gt["bbox_rtz"]
        ref = float(gt["centre_rtz"][1])
        g0, g1 = _arc_interval(b["theta_min_deg"], b["theta_max_deg"], b["full_circumference"], ref, R)
        best = (0.0, None)
        for d in defects:
            d0, d1 = _arc_interval(d.theta_min_deg, d.theta_max_deg, d.full_circumference, ref, R)
            iu = max(0.0, min(g1, d1) - max(g0, d0)) * max(0.0, min(b["z_max_mm"], d.z_max_mm)
                                                            - max(b["z_min_mm"], d.z_min_mm))
            union = (g1 - g0) * (b["z_max_mm"] - b["z_min_mm"]) + (d1 - d0) * (d.z_max_mm - d.z_min_mm) - iu
            iou = iu / union if union > 0 else 0.0
            if iou > best[0]:
                best = (iou, d)
        iou, d = best
        row = {"id": gt["id"], "kind": gt["kind"], "found": bool(iou >= 0.5), "index": None if d is None else d.index,
               "iou": round(iou, 4)}
        if d is not None:
            if b["full_circumference"] and d.full_circumference:
                e_arc = 0.0
            else:
                e_arc = math.radians(((d.centre_rtz[1] - ref + 180.0) % 360.0) - 180.0) * R
            e_ax = float(d.centre_rtz[2] - gt["centre_rtz"][2])
            row.update(centre_error_arc_mm=round(e_arc, 3), centre_error_axial_mm=round(e_ax, 3),
                       centre_error_mm=round(float(np.hypot(e_arc, e_ax)), 3))
            vis = gt.get("visible_region")
            if vis is not None:
                # against the region the defect's look darkens: what a camera can localize at best
                v_arc = 0.0 if b["full_circumference"] and d.full_circumference else \
                    math.radians(((d.centre_rtz[1] - vis["centre_rtz"][1] + 180.0) % 360.0) - 180.0) * R
                v_ax = float(d.centre_rtz[2] - vis["centre_rtz"][2])
                row["visible_region_centre_error_mm"] = round(float(np.hypot(v_arc, v_ax)), 3)
                row["visible_region_offset_mm"] = vis["offset_from_centre_mm"]
        rows.append(row)
    return rows
