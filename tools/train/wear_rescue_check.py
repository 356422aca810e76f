"""Would a second, lower detector threshold help the wear model if the verifier vouches for the box?

    .venv/bin/python tools/train/wear_rescue_check.py OUT.npz MAPSET [MAPSET ...]      # harvest (slow part)
    .venv/bin/python tools/train/wear_rescue_check.py OUT.npz --table                  # combinations

VALIDATION map sets only. For every map the shipped card's tile pass runs once; the merged, refined
boxes at each threshold of ``PASSES`` are kept with their detector score, the shipped verifier's
damage probability and the truth (box IoU). The table then scores a two-tier rule: a box of the
main pass (threshold ``t``, probability >= ``v``, as `localize` runs today) is kept as before, and
a box of a lower pass (``t_low``) is added when the verifier gives it >= ``p_high`` and it overlaps
no kept box (IoU < 0.3). Recall (one-to-one at IoU >= 0.5, by score), false positives per sound
map and on damaged maps, per rule; the rule of round 5 picks: <= 0.1 false positives per sound map,
then the most recall (ties: fewest false positives on damaged maps).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

PASSES = (0.04, 0.06, 0.08, 0.10, 0.12, 0.14, 0.16, 0.18, 0.20, 0.22)


def harvest(out: str, sets: list[str]) -> None:
    from lmdrepair.detect import registry
    from lmdrepair.detect.dataset import list_images
    from lmdrepair.detect.imageio import read_image
    from lmdrepair.detect.mapval import load_map_truth
    from lmdrepair.detect.tiling import BoxRefiner, map_tile_detections, verify_pass

    det = registry.load("wear")
    rows = {k: [] for k in ("set", "map", "pass_conf", "score", "prob", "x1", "y1", "x2", "y2")}
    gts, n_maps, set_names, map_sets = [], 0, [], []
    for s, src in enumerate(sets):
        src = Path(src)
        set_names.append(str(src))
        for p in list_images(src / "images"):
            truth = load_map_truth(p, src / "masks", src / "truth")
            raw = map_tile_detections(det, read_image(p), truth.px_per_mm, conf=0.02, full_turn=truth.full_turn)
            sx, sy = raw.scale_xy
            refiner, verifier = BoxRefiner(det, raw.image), verify_pass(det, raw)
            for b in truth.boxes:
                gts.append((s, n_maps, *b))
            for t in PASSES:
                d = raw.merged_split(t, polygons=False, refiner=refiner, verifier=None).kept
                prob = verifier.probabilities(d.boxes * [sx, sy, sx, sy]) if len(d) else np.zeros(0)
                for k, v in (("set", np.full(len(d), s)), ("map", np.full(len(d), n_maps)),
                             ("pass_conf", np.full(len(d), t)), ("score", d.scores), ("prob", prob),
                             ("x1", d.boxes[:, 0]), ("y1", d.boxes[:, 1]), ("x2", d.boxes[:, 2]),
                             ("y2", d.boxes[:, 3])):
                    rows[k].append(np.asarray(v, float))
            n_maps += 1
            map_sets.append(s)
            if n_maps % 25 == 0:
                print(f"{n_maps} maps", flush=True)
    np.savez_compressed(out, **{k: np.concatenate(v) for k, v in rows.items()},
                        gt=np.array(gts, float).reshape(-1, 6), sets=np.array(set_names), n_maps=n_maps,
                        map_sets=np.array(map_sets))
    print(f"wrote {out}: {n_maps} maps, {len(gts)} true defects")


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(2)
    area = lambda x: (x[:, 2:] - x[:, :2]).prod(1)  # noqa: E731
    return inter / np.maximum(area(a)[:, None] + area(b)[None, :] - inter, 1e-9)


def _count(boxes: np.ndarray, scores: np.ndarray, gt: np.ndarray) -> tuple[int, int]:
    """(true positives, false positives): one-to-one by descending score at IoU >= 0.5."""
    if not len(boxes):
        return 0, 0
    if not len(gt):
        return 0, len(boxes)
    iou = _iou(boxes[np.argsort(-scores, kind="stable")], gt)
    used = np.zeros(len(gt), bool)
    tp = 0
    for row in iou:
        row = np.where(used, -1, row)
        j = int(np.argmax(row))
        if row[j] >= 0.5:
            used[j] = True
            tp += 1
    return tp, len(boxes) - tp


def table(path: str, sound_words=("sound",)) -> None:
    z = np.load(path)
    sets = [str(s) for s in z["sets"]]
    sound_set = {i for i, s in enumerate(sets) if any(w in Path(s).name for w in sound_words)}
    boxes = np.column_stack([z["x1"], z["y1"], z["x2"], z["y2"]])
    gt = z["gt"]
    n_maps = int(z["n_maps"])
    map_set = dict(enumerate(z["map_sets"].astype(int)))
    by_map_pass = {}
    for i, (m, t) in enumerate(zip(z["map"].astype(int), z["pass_conf"])):
        by_map_pass.setdefault((m, round(float(t), 2)), []).append(i)
    gt_of = {}
    for r in gt:
        gt_of.setdefault(int(r[1]), []).append(r[2:])
    n_sound = sum(1 for m in range(n_maps) if map_set[m] in sound_set)
    n_gt = len(gt)
    results = []
    for t_main in (0.18, 0.20, 0.22):
        for v in (0.25, 0.35):
            for t_low in [None] + [t for t in PASSES if t < t_main - 1e-9]:
                for p_high in ([None] if t_low is None else (0.6, 0.7, 0.8, 0.9, 0.95, 0.98)):
                    tp = fp_d = fp_s = 0
                    for m in range(n_maps):
                        main = [i for i in by_map_pass.get((m, t_main), []) if z["prob"][i] >= v]
                        b, sc = boxes[main], z["score"][main]
                        if t_low is not None:
                            low = [i for i in by_map_pass.get((m, t_low), []) if z["prob"][i] >= p_high]
                            if low and len(b):
                                low = [i for i, o in zip(low, _iou(boxes[low], b).max(1)) if o < 0.3]
                            b = np.concatenate([b, boxes[low]]) if low else b
                            sc = np.concatenate([sc, z["score"][low]]) if low else sc
                        g = np.array(gt_of.get(m, []), float).reshape(-1, 4)
                        a, f = _count(b, sc, g)
                        tp += a
                        if map_set.get(m) in sound_set:
                            fp_s += f
                        else:
                            fp_d += f
                    results.append({"t": t_main, "v": v, "t_low": t_low, "p_high": p_high, "recall": tp / n_gt,
                                    "sound_fp_per_map": fp_s / max(n_sound, 1), "damaged_fp": fp_d})
    base = next(r for r in results if r["t"] == 0.22 and r["v"] == 0.25 and r["t_low"] is None)
    quiet = [r for r in results if r["sound_fp_per_map"] <= 0.1 + 1e-12]
    pick = max(quiet, key=lambda r: (round(r["recall"], 6), -r["damaged_fp"])) if quiet else None
    print(f"{n_maps} maps ({n_sound} sound), {n_gt} true defects")
    print("| t | v | t_low | p_high | recall % | sound FP/map | FP on damaged maps |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for r in sorted(results, key=lambda r: -r["recall"])[:25] + [base]:
        print(f"| {r['t']:.2f} | {r['v']:.2f} | {r['t_low'] if r['t_low'] is not None else '-'} | "
              f"{r['p_high'] if r['p_high'] is not None else '-'} | {100 * r['recall']:.1f} | "
              f"{r['sound_fp_per_map']:.3f} | {r['damaged_fp']} |")
    print(json.dumps({"base": base, "pick": pick}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("sets", nargs="*")
    ap.add_argument("--table", action="store_true")
    a = ap.parse_args()
    if a.table:
        table(a.out)
    else:
        harvest(a.out, a.sets)


if __name__ == "__main__":
    main()
