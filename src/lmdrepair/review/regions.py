"""The operator's edited regions: the page's state, validation of a save, and ``review/regions.json``.

A saved review (``DIR/review/regions.json``)::

    {"format": "lmdrepair-review", "version": 1,
     "based_on": "localize/defects.json", "based_on_sha256": "...",      # the localization it edits
     "spatial_map": {...},
     "regions": [{"id": 0, "origin": "detected" | "operator" | "verifier", "status": "accepted" | "rejected",
                  "detected_index": 0 | null, "edited": false,
                  "box_px": [x1, y1, x2, y2], "polygon_px": [[x, y], ...]}, ...],
     "localized": [ LocalizedDefect JSON of every accepted region, with "region_id" ]}

``verifier`` regions are the candidates the detector's second-stage verifier judged not damage
(``rejected_by_verifier`` of the localization): shown rejected, so that the operator can accept one.
Boxes are map pixels (x along θ, y along z). On a full-turn map a box may run past the
right edge (``x2`` up to ``x1 + width``): it wraps through θ = 0. ``lmdrepair run --from
plan-tof`` scans the accepted regions of this file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from lmdrepair.errors import InputError
from lmdrepair.io.safeload import load_json_mapping

FORMAT = "lmdrepair-review"
STATUSES = ("accepted", "rejected")
ORIGINS = ("detected", "operator", "verifier")
REGION_KEYS = {"id", "origin", "status", "detected_index", "edited", "box_px", "polygon_px", "score", "note"}
MAX_REGIONS = 1000
MAX_POLYGON = 5000


def _paths(run_dir: Path) -> tuple[Path, Path, Path]:
    run_dir = Path(run_dir)
    return run_dir / "localize" / "defects.json", run_dir / "map" / "map.png", run_dir / "review" / "regions.json"


def _load_json(path: Path, what: str) -> dict:
    if not path.exists():
        raise InputError(f"{path}: no {what} (run `lmdrepair run ... --to localize` first)")
    return load_json_mapping(path, what)


def review_state(run_dir: Path) -> dict:
    """What the page shows: the map size and scale, and the regions (the saved review if it is current,
    else every detection, accepted, then every candidate the verifier dropped, rejected)."""
    from lmdrepair.inspect.spatial_map import SpatialMap
    from lmdrepair.run.manifest import hash_path

    defects_path, map_path, rev_path = _paths(run_dir)
    loc = _load_json(defects_path, "localization")
    if not map_path.is_file():
        raise InputError(f"{map_path}: no map image")
    try:
        sm = loc["spatial_map"]
        smap = SpatialMap(float(sm["px_per_mm"]), float(sm["radius_mm"]), float(sm["theta0_deg"]),
                          float(sm["z0_mm"]), int(sm["width_px"]), int(sm["height_px"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{defects_path}: no valid spatial_map ({exc})") from None
    regions = [{"id": i, "origin": "detected", "status": "accepted", "detected_index": d["index"], "edited": False,
                "score": d.get("score"), "box_px": d["box_px"], "polygon_px": d.get("polygon_px", []),
                "note": "" if d.get("repairable") else d.get("reason", "")}
               for i, d in enumerate(loc.get("defects", []))]
    cands = loc.get("rejected_by_verifier", [])
    if not isinstance(cands, list) or not all(isinstance(c, dict) and isinstance(c.get("box_px"), list)
                                              and isinstance(c.get("damage_prob"), (int, float)) for c in cands):
        raise InputError(f"{defects_path}: rejected_by_verifier must be a list of {{box_px, damage_prob, ...}}")
    regions += [{"id": len(regions) + k, "origin": "verifier", "status": "rejected", "detected_index": None,
                 "edited": False, "score": c.get("score"), "box_px": c["box_px"], "polygon_px": [],
                 "note": f"verifier: damage probability {float(c['damage_prob']):.2f}"}
                for k, c in enumerate(cands)]
    saved = False
    if rev_path.is_file():
        try:
            # the page saves over this file: read it as strictly, but not as an input of the run
            rev = load_json_mapping(rev_path, "saved review", note=False)
            if rev.get("based_on_sha256") == hash_path(defects_path):
                regions, saved = rev["regions"], True
        except (InputError, KeyError):
            pass  # an unreadable old review is replaced by the next save
    return {"map": {"width_px": smap.width_px, "height_px": smap.height_px, "px_per_mm": smap.px_per_mm,
                    "radius_mm": smap.radius_mm, "theta0_deg": smap.theta0_deg, "z0_mm": smap.z0_mm,
                    "full_turn": smap.full_turn},
            "model": loc.get("model"), "regions": regions, "saved": saved, "save_path": str(rev_path)}


def _num(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"{what}: {v!r} is not a finite number")
    return float(v)


def validate_regions(payload: object, width_px: int, height_px: int, full_turn: bool) -> list[dict]:
    """Check a save from the page; returns the normalised region list. Malformed → :class:`InputError`."""
    if not isinstance(payload, dict) or not isinstance(payload.get("regions"), list):
        raise InputError("review save: expected a JSON object with a 'regions' list")
    extra = set(payload) - {"regions"}
    if extra:
        raise InputError(f"review save: unknown field(s) {', '.join(sorted(extra))}")
    regs = payload["regions"]
    if len(regs) > MAX_REGIONS:
        raise InputError(f"review save: {len(regs)} regions (at most {MAX_REGIONS})")
    out, ids = [], set()
    for i, r in enumerate(regs):
        where = f"review save: region {i}"
        if not isinstance(r, dict):
            raise InputError(f"{where}: not an object")
        unknown = set(r) - REGION_KEYS
        if unknown:
            raise InputError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}")
        for key in ("id", "origin", "status", "box_px"):
            if key not in r:
                raise InputError(f"{where}: missing field {key}")
        rid = r["id"]
        if isinstance(rid, bool) or not isinstance(rid, int) or rid < 0 or rid in ids:
            raise InputError(f"{where}: id must be a distinct integer >= 0, got {rid!r}")
        ids.add(rid)
        if r["origin"] not in ORIGINS:
            raise InputError(f"{where}: origin must be one of {', '.join(ORIGINS)}, got {r['origin']!r}")
        if r["status"] not in STATUSES:
            raise InputError(f"{where}: status must be one of {', '.join(STATUSES)}, got {r['status']!r}")
        box = r["box_px"]
        if not isinstance(box, list) or len(box) != 4:
            raise InputError(f"{where}: box_px must be [x1, y1, x2, y2]")
        x1, y1, x2, y2 = (_num(v, f"{where}: box_px") for v in box)
        if not (x2 - x1 >= 1.0 and y2 - y1 >= 1.0):
            raise InputError(f"{where}: box_px {box} is empty or inverted (x2 > x1 and y2 > y1, >= 1 px)")
        x_max = x1 + width_px if full_turn else width_px
        if not (0 <= x1 < width_px and x2 <= x_max + 1e-6 and 0 <= y1 and y2 <= height_px + 1e-6):
            raise InputError(f"{where}: box_px {[round(v, 1) for v in (x1, y1, x2, y2)]} lies outside the "
                             f"{width_px} x {height_px} px map")
        poly = r.get("polygon_px", []) or []
        if not isinstance(poly, list) or len(poly) > MAX_POLYGON:
            raise InputError(f"{where}: polygon_px must be a list of at most {MAX_POLYGON} [x, y] points")
        pts = []
        for p in poly:
            if not isinstance(p, list) or len(p) != 2:
                raise InputError(f"{where}: polygon_px entries must be [x, y] pairs")
            pts.append([_num(p[0], f"{where}: polygon_px"), _num(p[1], f"{where}: polygon_px")])
        if pts and len(pts) < 3:
            raise InputError(f"{where}: polygon_px needs at least 3 points (or none)")
        outside = [q for q in pts if not (-1.0 <= q[0] <= x_max + 1.0 and -1.0 <= q[1] <= height_px + 1.0)]
        if outside:
            raise InputError(f"{where}: polygon_px point {[round(v, 1) for v in outside[0]]} lies outside the "
                             f"{width_px} x {height_px} px map")
        di = r.get("detected_index")
        if di is not None and (isinstance(di, bool) or not isinstance(di, int)):
            raise InputError(f"{where}: detected_index must be an integer or null")
        if r["origin"] == "detected" and di is None:
            raise InputError(f"{where}: a detected region needs its detected_index")
        out.append({"id": rid, "origin": r["origin"], "status": r["status"], "detected_index": di,
                    "edited": bool(r.get("edited", False)) or r["origin"] == "operator",
                    "score": r.get("score") if isinstance(r.get("score"), (int, float)) else None,
                    "box_px": [x1, y1, x2, y2], "polygon_px": pts, "note": str(r.get("note", ""))[:200]})
    return out


def save_review(run_dir: Path, payload: object, max_arc_mm: float | None = None,
                max_axial_mm: float | None = None) -> Path:
    """Validate ``payload`` (the page's ``{"regions": [...]}``), localize the accepted regions and write
    ``review/regions.json`` atomically. Nothing is written when the payload is malformed."""
    from lmdrepair.detect.onnx import Detections
    from lmdrepair.inspect.localize import localize_detections
    from lmdrepair.inspect.spatial_map import SpatialMap
    from lmdrepair.io.atomic import atomic_write_text
    from lmdrepair.run.manifest import hash_path

    defects_path, _, rev_path = _paths(run_dir)
    loc = _load_json(defects_path, "localization")
    sm = loc["spatial_map"]
    smap = SpatialMap(float(sm["px_per_mm"]), float(sm["radius_mm"]), float(sm["theta0_deg"]), float(sm["z0_mm"]),
                      int(sm["width_px"]), int(sm["height_px"]))
    regions = validate_regions(payload, smap.width_px, smap.height_px, smap.full_turn)
    n_det = len(loc.get("defects", []))
    for r in regions:
        if r["detected_index"] is not None and not 0 <= r["detected_index"] < n_det:
            raise InputError(f"review save: region {r['id']}: detected_index {r['detected_index']} is not one of "
                             f"the {n_det} detections")
    acc = [r for r in regions if r["status"] == "accepted"]
    if acc:
        dets = Detections(np.array([r["box_px"] for r in acc], float),
                          np.array([1.0 if r["score"] is None else float(r["score"]) for r in acc]),
                          np.zeros(len(acc), np.int64),
                          [np.array(r["polygon_px"], float).reshape(-1, 2) for r in acc])
        localized = localize_detections(dets, smap, max_arc_mm, max_axial_mm)
    else:
        localized = []
    docs = []
    for r, d in zip(acc, localized):
        j = d.to_json()
        j["index"] = r["id"]
        j["region_id"] = r["id"]
        j["origin"] = r["origin"]
        docs.append(j)
    doc = {"format": FORMAT, "version": 1, "based_on": "localize/defects.json",
           "based_on_sha256": hash_path(defects_path), "spatial_map": smap.to_json(), "regions": regions,
           "localized": docs}
    atomic_write_text(rev_path, json.dumps(doc, indent=1) + "\n")
    return rev_path
