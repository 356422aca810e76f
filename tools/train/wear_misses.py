"""List the true defects a wear model misses on labelled maps, with the parameters they were drawn with.

    .venv/bin/python tools/train/wear_misses.py [--model wear] MAPSET [MAPSET ...]

For every true instance that no box of the model's operating point overlaps with IoU ≥ 0.5 (as
``detect val`` counts it), prints the map, the best IoU at the operating point, the box that overlaps
it best at a low threshold (0.01, no verifier) with its IoU and score, and the defect's entry of the
part (kind, size, depth, pit count ...). Validation sets only: it explains misses, it chooses nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if len(b) == 0:
        return np.zeros(0)
    x1, y1 = np.maximum(a[:2], b[:, :2]).T
    x2, y2 = np.minimum(a[2:], b[:, 2:]).T
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) - inter)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sets", nargs="+")
    ap.add_argument("--model", default="wear")
    a = ap.parse_args()

    from lmdrepair.detect import registry
    from lmdrepair.detect.imageio import read_image
    from lmdrepair.detect.mapval import load_map_truth
    from lmdrepair.detect.tiling import predict_map

    det = registry.load(a.model)
    for src in map(Path, a.sets):
        for p in sorted((src / "images").glob("*.png")):
            t = load_map_truth(p, src / "masks", src / "truth")
            doc = json.loads((src / "truth" / f"{p.stem}.json").read_text())
            inst = {int(k): int(v) for k, v in doc.get("instances", {}).items()}
            img = read_image(p)
            d = predict_map(det, img, t.px_per_mm, full_turn=t.full_turn)
            low = predict_map(det, img, t.px_per_mm, full_turn=t.full_turn, conf=0.01, verify=False)
            for i, box in zip(t.ids, t.boxes):
                at_op = _iou(box, d.boxes)
                if len(at_op) and at_op.max() >= 0.5:
                    continue
                part = doc["part"]["defects"][inst.get(int(i), int(i) - 1)]
                ious = _iou(box, low.boxes)
                k = int(np.argmax(ious)) if len(ious) else -1
                params = {n: round(v, 2) if isinstance(v, float) else v for n, v in part.items() if n not in ("seed", "name")}
                print(f"{src.name}/{p.stem} box {box.astype(int).tolist()}: best IoU {at_op.max() if len(at_op) else 0:.2f}; "
                      + (f"low-threshold best IoU {ious[k]:.2f} score {low.scores[k]:.3f}" if k >= 0 else "no box at all")
                      + f" | {params}", flush=True)


if __name__ == "__main__":
    main()
