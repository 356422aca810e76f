"""Validation of a damage model on whole unwrapped surface maps (mask layout).

A mask-layout folder (``lmdrepair sim map-set`` writes one) holds
``images/<stem>.png``, ``masks/<stem>.png`` (instance ids, 0 = sound) and
optionally ``truth/<stem>.json`` (map geometry: ``px_per_mm``, ``radius_mm``,
``width_px``; defects with their ``kind``). Each map is run whole, the way
``localize`` runs it (:func:`lmdrepair.detect.tiling.predict_map`: resampled to the
model's scale, tiled, merged, seam-aware for full-turn maps); its ground truth is
one box per instance id. Metrics are box P/R at the model's operating threshold,
AP@0.5 and AP@0.5:0.95, recall per defect kind, and the mask IoU of every found
instance (predicted polygon against the true mask).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from lmdrepair.detect.dataset import list_images
from lmdrepair.detect.imageio import read_image
from lmdrepair.detect.metrics import ImageResult, evaluate
from lmdrepair.detect.onnx import Detections, OnnxDetector, box_iou
from lmdrepair.errors import InputError
from lmdrepair.io.atomic import atomic_output_dir

# scores down to this enter the APs (lower ones only cost merge time on whole maps)
AP_MIN_SCORE = 0.01


@dataclass
class MapTruth:
    """Ground truth of one map: instance ``ids`` (N,), ``boxes`` (N, 4) px x1y1x2y2 (end exclusive),
    ``kinds`` per instance (``"damage"`` when unknown), the label image (H, W), geometry if known."""

    image: Path
    ids: np.ndarray
    boxes: np.ndarray
    kinds: list[str]
    labels: np.ndarray
    px_per_mm: float | None
    full_turn: bool


def load_map_truth(image: Path, masks_dir: Path, truth_dir: Path) -> MapTruth:
    """Read one map's label image (and truth JSON when present)."""
    import cv2

    mpath = masks_dir / f"{image.stem}.png"
    if not mpath.is_file():
        raise InputError(f"{image}: image has no mask {mpath}")
    labels = cv2.imread(str(mpath), cv2.IMREAD_UNCHANGED)
    if labels is None or labels.size == 0:
        raise InputError(f"{mpath}: unreadable or empty mask")
    if labels.ndim == 3:
        labels = labels[..., 0]
    ids = np.array([i for i in np.unique(labels) if i != 0], np.int64)
    boxes = []
    for i in ids:
        rr, cc = np.nonzero(labels == i)
        boxes.append([cc.min(), rr.min(), cc.max() + 1, rr.max() + 1])
    kinds = ["damage"] * len(ids)
    ppm, full_turn = None, False
    tpath = truth_dir / f"{image.stem}.json"
    if tpath.is_file():
        try:
            t = json.loads(tpath.read_text())
            ppm = float(t["px_per_mm"])
            full_turn = abs(float(t["width_px"]) - 2 * math.pi * float(t["radius_mm"]) * ppm) <= 1.0
            by_id = {int(d["id"]) + 1: d["kind"] for d in t.get("defects", [])}
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise InputError(f"{tpath}: garbled map truth (needs px_per_mm, radius_mm, width_px)") from None
        kinds = [by_id.get(int(i), "damage") for i in ids]
    return MapTruth(image, ids, np.asarray(boxes, np.float64).reshape(-1, 4), kinds, labels, ppm, full_turn)


def _mask_ious(truth: MapTruth, d: Detections, conf: float) -> list[float]:
    """For each true instance found at IoU ≥ 0.5 above ``conf``: IoU of the predicted polygon with its mask."""
    import cv2

    keep = np.nonzero(d.scores >= conf)[0]
    if not len(keep) or not len(truth.ids) or not d.polygons:
        return []
    H, W = truth.labels.shape
    iou = box_iou(truth.boxes, d.boxes[keep])
    out = []
    for g in range(len(truth.ids)):
        j = int(np.argmax(iou[g]))
        if iou[g, j] < 0.5:
            continue
        poly = d.polygons[keep[j]]
        if len(poly) < 3:
            continue
        pred = np.zeros((H, W + W), np.uint8)  # room for a polygon that wraps past the seam
        cv2.fillPoly(pred, [np.round(poly).astype(np.int32)], 1)
        pm = (pred[:, :W] | pred[:, W:]).astype(bool)
        gm = truth.labels == truth.ids[g]
        out.append(float((pm & gm).sum() / max((pm | gm).sum(), 1)))
    return out


def validate_maps(
    det: OnnxDetector, src: str | Path, out: str | Path | None = None, conf: float | None = None,
    px_per_mm: float | None = None, annotate: int = 12,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Run ``det`` on every map of a mask-layout folder; JSON-ready metrics (fractions in [0, 1]).

    ``conf`` (default: the model's operating threshold) sets P, R and the recalls per kind;
    ``px_per_mm`` gives the scale of maps that have no truth JSON. With ``out``, writes
    ``metrics.json``, ``per_kind.md``, ``pr_curve.png`` and the first ``annotate`` maps as
    ``maps/<stem>.png`` (truth green, predictions red) there, atomically.
    """
    import cv2

    from lmdrepair.detect import plots
    from lmdrepair.detect.tiling import predict_map

    src = Path(src)
    images = list_images(src / "images") if (src / "images").is_dir() else []
    if not images:
        raise InputError(f"{src / 'images'}: no images")
    conf = det.conf if conf is None else float(conf)
    if "damage" not in det.names:
        raise InputError(f"{det.path}: model has no class 'damage' ({', '.join(det.names)})")
    cls = det.names.index("damage")
    results, kinds_found, mask_ious, drawn = [], {}, [], {}
    t0 = time.perf_counter()
    for k, p in enumerate(images):
        truth = load_map_truth(p, src / "masks", src / "truth")
        img = read_image(p)
        if img.shape[:2] != truth.labels.shape:
            raise InputError(f"{p}: mask size {truth.labels.shape[::-1]} differs from image {img.shape[1::-1]}")
        d = predict_map(det, img, truth.px_per_mm or px_per_mm, conf=AP_MIN_SCORE, full_turn=truth.full_turn)
        d = d.take(np.nonzero(d.classes == cls)[0])
        results.append(ImageResult(truth.boxes, np.full(len(truth.ids), cls, np.int64), d.boxes, d.scores, d.classes))
        op = d.scores >= conf
        hit = (box_iou(truth.boxes, d.boxes[op]) >= 0.5).any(1) if op.any() else np.zeros(len(truth.ids), bool)
        for kind, h in zip(truth.kinds, hit):
            n, f = kinds_found.get(kind, (0, 0))
            kinds_found[kind] = (n + 1, f + int(h))
        mask_ious += _mask_ious(truth, d, conf)
        if out is not None and k < annotate:
            vis = img.copy()
            for b in truth.boxes.astype(int):
                cv2.rectangle(vis, (b[0], b[1]), (b[2] - 1, b[3] - 1), (0, 200, 0), 2)
            drawn[p.stem] = plots.annotate(vis, d.take(np.nonzero(op)[0]), det.names)
        if progress:
            progress(k + 1, len(images))
    dt = time.perf_counter() - t0
    m = evaluate(results, det.names, conf)
    curves = m.pop("curves")
    m.pop("confusion_matrix")
    m["per_kind_recall"] = {k: {"instances": n, "found": f, "recall": f / n} for k, (n, f) in sorted(kinds_found.items())}
    m["mask_iou_mean"] = float(np.mean(mask_ious)) if mask_ious else float("nan")
    m["mask_iou_median"] = float(np.median(mask_ious)) if mask_ious else float("nan")
    m["model"] = str(det.path)
    m["data"] = str(src)
    m["evaluation"] = "whole maps via predict_map (model scale, tiles, seam-aware); box IoU >= 0.5"
    if out is not None:
        with atomic_output_dir(Path(out)) as stage:
            (stage / "metrics.json").write_text(json.dumps(m, indent=1) + "\n")
            (stage / "per_kind.md").write_text(per_kind_table(m) + "\n")
            (stage / "pr_curve.png").write_bytes(plots.pr_png({"damage": curves["damage"]},
                                                              {"damage": m["per_class"]["damage"]}, m["map50"]))
            if drawn:
                (stage / "maps").mkdir()
                for stem, png in drawn.items():
                    (stage / "maps" / f"{stem}.png").write_bytes(png)
    m["seconds_per_map"] = dt / len(images)  # not in metrics.json (outputs are deterministic)
    return m


def per_kind_table(m: dict) -> str:
    """Markdown: recall per defect kind at the operating threshold, then the overall box metrics (%)."""
    rows = ["| defect kind | instances | found | recall % |", "|---|---:|---:|---:|"]
    for kind, r in m["per_kind_recall"].items():
        rows.append(f"| {kind} | {r['instances']} | {r['found']} | {100 * r['recall']:.1f} |")
    rows += ["", f"maps {m['images']}, instances {m['instances']}, threshold {m['conf']:.3g}: "
             f"P {100 * m['precision']:.1f} %, R {100 * m['recall']:.1f} %, box mAP@0.5 {100 * m['map50']:.1f} %, "
             f"mAP@0.5:0.95 {100 * m['map50_95']:.1f} %, mask IoU mean {100 * m['mask_iou_mean']:.1f} %"]
    return "\n".join(rows)
