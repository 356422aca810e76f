"""Which tile size keeps a detector's accuracy on big images? NEU-DET validation images as mosaics (4×4 by default).

    .venv/bin/python tools/train/tile_check.py DATA_YAML [--model neu-det] [--split val]
        [--settings TILE:INPUT:OVERLAP,...] [--cells 4] [--orders 1]

A stitched map is far larger than a 200×200 NEU-DET image, so ``detect predict`` tiles it. Each
mosaic (``--cells`` × ``--cells`` validation images of 200 px, 800×800 px by default, each at its own pixel scale,
boxes shifted with them) is run
through :func:`lmdrepair.detect.tiling.predict_tiled` at each setting, and scored with the same
COCO-style metrics as ``detect val``. Printed: one JSON line per setting (tile, network input,
overlap, tiles per mosaic, mAP@0.5, mAP@0.5:0.95, per-class AP@0.5) plus single images as the
reference. ``--orders K`` builds the mosaics from K shuffles of the split, so that each image
is seen at K places relative to the tile cuts (less noise from where the cuts happen to fall).
Validation data only: this picks the card's tile, so it must not see the test split.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--model", default="neu-det")
    ap.add_argument("--split", default="val")
    ap.add_argument("--iou", type=float, default=None)
    ap.add_argument("--settings", default=None,
                    help="comma-separated TILE:INPUT:OVERLAP (map px : network px : map px); default: four reference settings")
    ap.add_argument("--cells", type=int, default=4, help="mosaic of CELLS x CELLS images")
    ap.add_argument("--orders", type=int, default=1, help="shuffles of the split to build mosaics from")
    a = ap.parse_args()

    from lmdrepair.detect import registry
    from lmdrepair.detect.imageio import read_image
    from lmdrepair.detect.metrics import ImageResult, evaluate
    from lmdrepair.detect.tiling import predict_tiled, tile_grid
    from lmdrepair.detect.val import load_ground_truth

    anns, _ = load_ground_truth(a.data, a.split)
    if a.cells < 1 or a.orders < 1 or a.cells ** 2 > len(anns):
        ap.error(f"--cells {a.cells} / --orders {a.orders}: need >= 1 each and cells² <= {len(anns)} images")
    det = registry.load(a.model, threads=2)
    iou = det.iou if a.iou is None else a.iou
    rng = np.random.default_rng(0)
    n, cell = a.cells, 200
    starts = [(order, k) for order in (rng.permutation(len(anns)) for _ in range(a.orders))
              for k in range(0, len(anns) - n * n + 1, n * n)]
    mosaics = []
    for order, k in starts:
        img = np.zeros((n * cell, n * cell, 3), np.uint8)
        boxes, classes = [], []
        for j, i in enumerate(order[k:k + n * n]):
            im = read_image(anns[i].image)[:cell, :cell]
            y, x = cell * (j // n), cell * (j % n)
            img[y:y + im.shape[0], x:x + im.shape[1]] = im
            boxes.append(np.clip(anns[i].boxes, 0, cell) + [x, y, x, y])
            classes.append(anns[i].classes)
        mosaics.append((img, np.concatenate(boxes), np.concatenate(classes)))
    settings = [(det.imgsz, det.imgsz, 32), (448, 448, 64), (640, 640, 64), (det.imgsz * 2, det.imgsz, det.imgsz // 2)]
    if a.settings:
        try:
            settings = [tuple(int(v) for v in item.split(":")) for item in a.settings.split(",")]
        except ValueError:
            settings = []
        if not settings or any(len(t) != 3 for t in settings):
            ap.error(f"--settings {a.settings!r}: expected TILE:INPUT:OVERLAP[,TILE:INPUT:OVERLAP...] in px")
    tile0, input0, overlap0 = det.tile, det.tile_imgsz, det.overlap
    for tile, size, overlap in settings:
        det.tile, det.tile_imgsz, det.overlap = tile, size, overlap  # this setting as the card's
        res = []
        for img, gb, gc in mosaics:
            d = predict_tiled(det, img, tile, overlap, 0.001, iou)
            res.append(ImageResult(gb, gc, d.boxes, d.scores, d.classes))
        m = evaluate(res, det.names, 0.25)
        print(json.dumps({"tile": tile, "network_input": size, "overlap": overlap, "iou": iou,
                          "tiles_per_mosaic": int(len(tile_grid(n * cell, n * cell, tile, overlap))),
                          "mosaics": len(mosaics), "map50": round(m["map50"], 4), "map50_95": round(m["map50_95"], 4),
                          "ap50": {k: round(c["ap50"], 3) for k, c in m["per_class"].items()}}), flush=True)
    det.tile, det.tile_imgsz, det.overlap = tile0, input0, overlap0


if __name__ == "__main__":
    main()
