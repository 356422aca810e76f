"""Training and validation crops for the wear verifier: the detector's own boxes on labelled maps.

    .venv/bin/python tools/train/verify_harvest.py OUT.npz MAPSET [MAPSET ...] [--model wear] [--gt-jitter 2]
        [--seam-wrap]

Each MAPSET is a mask-layout folder (``lmdrepair sim map-set``). Every map is run as
``localize`` runs it (:func:`lmdrepair.detect.tiling.map_tile_detections`, merged with the
hysteresis and refined boxes) at the thresholds of ``--conf`` (default 0.1 and 0.25: the
merged boxes depend on the threshold). Each box, in the working image at the model's
scale, is labelled 1 when it matches a true instance at box IoU >= 0.5 (it would count
as found), 0 when it overlaps no instance (IoU < 0.1 and under 30 % of its own area
inside one), else -1 (ignored in training). ``--gt-jitter K`` adds K crops per true
instance with its box jittered by up to 10 % of its size (label 1, source 1). ``--seam-wrap``:
crops of full-turn maps wrap round the seam (the card key ``verifier.seam_wrap`` of the
model trained on them; :func:`lmdrepair.detect.verify.verifier_inputs`).

Writes one npz: ``crops`` (N, 64, 64, 3) uint8, ``features`` (N, 4) float32, ``label``,
``score`` (detector), ``iou`` (best with a true box), ``source`` (0 detector, 1 jittered
truth), ``map`` (index into ``maps``), ``conf`` (harvest threshold), ``maps``, ``sets``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("sets", nargs="+")
    ap.add_argument("--model", default="wear")
    ap.add_argument("--conf", type=float, nargs="+", default=[0.1, 0.25])
    ap.add_argument("--gt-jitter", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seam-wrap", action="store_true")
    a = ap.parse_args()

    from lmdrepair.detect import registry
    from lmdrepair.detect.dataset import list_images
    from lmdrepair.detect.imageio import read_image
    from lmdrepair.detect.mapval import load_map_truth
    from lmdrepair.detect.onnx import box_iou
    from lmdrepair.detect.tiling import MEMBER_RATIO, BoxRefiner, map_tile_detections
    from lmdrepair.detect.verify import verifier_inputs

    det = registry.load(a.model)
    rng = np.random.default_rng(a.seed)
    cols: dict[str, list] = {k: [] for k in ("crops", "features", "label", "score", "iou", "source", "map", "conf")}
    maps, set_of = [], []
    for s, src in enumerate(a.sets):
        src = Path(src)
        images = list_images(src / "images")
        for n, p in enumerate(images):
            truth = load_map_truth(p, src / "masks", src / "truth")
            raw = map_tile_detections(det, read_image(p), truth.px_per_mm, conf=min(a.conf) * MEMBER_RATIO,
                                      full_turn=truth.full_turn)
            sx, sy = raw.scale_xy
            gt = truth.boxes * [sx, sy, sx, sy]
            refiner = BoxRefiner(det, raw.image)
            turn = raw.turn_width if a.seam_wrap else None
            seen: set[bytes] = set()
            m = len(maps)
            maps.append(str(p))
            set_of.append(s)
            for t in a.conf:
                d = raw.merged(t, polygons=False, refiner=refiner)
                boxes = d.boxes * [sx, sy, sx, sy]
                new = [i for i, b in enumerate(boxes) if b.tobytes() not in seen]
                seen.update(boxes[i].tobytes() for i in new)
                if not new:
                    continue
                boxes, scores = boxes[new], d.scores[new]
                iou = box_iou(boxes, gt).max(1) if len(gt) else np.zeros(len(boxes))
                if len(gt):
                    lt = np.maximum(boxes[:, None, :2], gt[None, :, :2])
                    rb = np.minimum(boxes[:, None, 2:], gt[None, :, 2:])
                    inside = (np.clip(rb - lt, 0, None).prod(2) / np.maximum(
                        (boxes[:, 2:] - boxes[:, :2]).prod(1), 1e-9)[:, None]).max(1)
                else:
                    inside = np.zeros(len(boxes))
                label = np.where(iou >= 0.5, 1, np.where((iou < 0.1) & (inside < 0.3), 0, -1))
                crops, feats = verifier_inputs(raw.image, boxes, det.px_per_mm, turn)
                for k, v in (("crops", crops), ("features", feats), ("label", label), ("score", scores),
                             ("iou", iou), ("source", np.zeros(len(boxes))), ("map", np.full(len(boxes), m)),
                             ("conf", np.full(len(boxes), t))):
                    cols[k].append(v)
            if a.gt_jitter and len(gt):
                g = np.repeat(gt, a.gt_jitter, axis=0)
                wh = np.repeat(gt[:, 2:] - gt[:, :2], 2, axis=1).repeat(a.gt_jitter, axis=0)
                g = g + rng.uniform(-0.1, 0.1, g.shape) * wh
                crops, feats = verifier_inputs(raw.image, g, det.px_per_mm, turn)
                for k, v in (("crops", crops), ("features", feats), ("label", np.ones(len(g))),
                             ("score", np.full(len(g), np.nan)), ("iou", np.ones(len(g))),
                             ("source", np.ones(len(g))), ("map", np.full(len(g), m)),
                             ("conf", np.full(len(g), np.nan))):
                    cols[k].append(v)
            if (n + 1) % 25 == 0:
                print(f"{src}: {n + 1}/{len(images)}", flush=True)
    out = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    out["label"] = out["label"].astype(np.int8)
    out["source"] = out["source"].astype(np.int8)
    out["map"] = out["map"].astype(np.int32)
    np.savez_compressed(a.out, **out, maps=np.array(maps), sets=np.array(a.sets), set_of=np.array(set_of))
    lab = out["label"][out["source"] == 0]
    print(f"wrote {a.out}: {len(out['label'])} crops; detector boxes: {int((lab == 1).sum())} damage, "
          f"{int((lab == 0).sum())} not damage, {int((lab == -1).sum())} ignored; {len(maps)} maps")


if __name__ == "__main__":
    main()
