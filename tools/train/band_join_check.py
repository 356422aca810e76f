"""Would joining boxes that line up along the turn (fragments of one pit band) raise recall? Validation only.

    .venv/bin/python tools/train/band_join_check.py MAPSET [MAPSET ...] [--conf 0.22]

Runs the shipped wear model (refined boxes, verifier on) on every map, then joins boxes whose axial
extents overlap by at least ``z`` of the taller one and whose gap along the turn is at most ``gap`` mm
(across the seam on full-turn maps; a join that closes the turn becomes a full band), and prints, per
rule, the recall over the damaged sets and the false positives per sound map (a set with no true
instance is a sound set). The first line is the model as shipped (no join). Decided 2026-12-15: not
built (docs/models.md, wear round 6).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def join_boxes(b: np.ndarray, s: np.ndarray, width: float, ppm: float, full: bool, gap_mm: float,
               z_overlap: float) -> tuple[np.ndarray, np.ndarray]:
    """Union-find join of (N, 4) boxes ``b`` (image px) with scores ``s``; joined score = max."""
    n = len(b)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    h = b[:, 3] - b[:, 1]
    for i in range(n):
        for j in range(i + 1, n):
            if min(b[i, 3], b[j, 3]) - max(b[i, 1], b[j, 1]) < z_overlap * max(h[i], h[j]):
                continue
            gap = max(b[i, 0], b[j, 0]) - min(b[i, 2], b[j, 2])
            if full:
                lo, hi = (i, j) if b[i, 0] <= b[j, 0] else (j, i)
                gap = min(gap, b[lo, 0] + width - b[hi, 2])
            if gap <= gap_mm * ppm:
                parent[root(j)] = root(i)
    roots = np.array([root(i) for i in range(n)])
    boxes, scores = [], []
    for r in np.unique(roots):
        g = b[roots == r]
        x1, x2 = g[:, 0].min(), g[:, 2].max()
        if full and len(g) > 1:  # the shortest arc holding every piece
            starts = g[:, 0] % width
            ends = starts + (g[:, 2] - g[:, 0])
            best = min(((s0, max(e if a >= s0 else e + width for a, e in zip(starts, ends))) for s0 in starts),
                       key=lambda t: t[1] - t[0])
            x1, x2 = best if best[1] - best[0] < width - 1 else (0.0, width)
        boxes.append([x1, g[:, 1].min(), x2, g[:, 3].max()])
        scores.append(s[roots == r].max())
    return np.asarray(boxes, float).reshape(-1, 4), np.asarray(scores, float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sets", nargs="+")
    ap.add_argument("--conf", type=float, default=None)
    a = ap.parse_args()

    from lmdrepair.detect import registry
    from lmdrepair.detect.imageio import read_image
    from lmdrepair.detect.mapval import load_map_truth
    from lmdrepair.detect.metrics import ImageResult, match_image
    from lmdrepair.detect.tiling import predict_map

    det = registry.load("wear")
    conf = det.conf if a.conf is None else a.conf
    maps = []
    for src in map(Path, a.sets):
        for p in sorted((src / "images").glob("*.png")):
            t = load_map_truth(p, src / "masks", src / "truth")
            img = read_image(p)
            d = predict_map(det, img, t.px_per_mm, conf=conf, full_turn=t.full_turn)
            maps.append((src, t.boxes, d.boxes, d.scores, img.shape[1], t.px_per_mm, t.full_turn))
    sound = {src for src in {m[0] for m in maps} if not any(len(m[1]) for m in maps if m[0] == src)}
    rules = [None] + [(g, z) for g in (0, 3, 6, 10, 20, 40, 80) for z in (0.5, 0.7, 0.85)]
    for rule in rules:
        tp = n_gt = fp_sound = n_sound = 0
        for src, gt, b, s, w, ppm, full in maps:
            if rule is not None and len(b) > 1:
                b, s = join_boxes(b, s, w, ppm, full, *rule)
            if src in sound:
                fp_sound += len(b)
                n_sound += 1
            elif len(gt):
                n_gt += len(gt)
                if len(b):
                    tp += int(match_image(ImageResult(gt, np.zeros(len(gt), int), b, s, np.zeros(len(b), int)),
                                          np.array([0.5])).sum())
        name = "as shipped" if rule is None else f"gap <= {rule[0]} mm, axial overlap >= {rule[1]}"
        print(f"{name}: recall {100 * tp / max(n_gt, 1):.1f} % ({tp}/{n_gt}), false positives per sound map "
              f"{fp_sound / max(n_sound, 1):.3f}", flush=True)


if __name__ == "__main__":
    main()
