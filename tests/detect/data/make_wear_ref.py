"""Reference output of the shipped wear segmenter, from torch (needs the train extra).

    YOLO_CONFIG_DIR=/tmp/yc python tests/detect/data/make_wear_ref.py WEIGHTS.pt

Renders the virtual cell's ``small`` part as an unwrapped map at the model's 3 px/mm
(look seed 0), stores the 256×256 tile around its wear defect as ``wear_tile.png``, and
writes ``wear_ref.json``: the sha256 of ``src/lmdrepair/models/wear.onnx`` (the export of
WEIGHTS) and ultralytics' boxes, scores and mask areas on that tile (conf 0.1, NMS IoU
0.7). Rerun after shipping a new model.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ONNX = HERE.parents[2] / "src" / "lmdrepair" / "models" / "wear.onnx"


def tile_image():
    import numpy as np

    from lmdrepair.sim import Workpiece, preset_part, render_surface_map

    m = render_surface_map(Workpiece(preset_part("small")), 3.0, seed=0, vary=True)
    x1, y1, x2, y2 = m.boxes[m.kinds.index("wear")]
    cx, cy = (x1 + x2) // 2, (y1 + y2) // 2
    x0 = int(np.clip(cx - 128, 0, m.image.shape[1] - 256))
    y0 = int(np.clip(cy - 128, 0, m.image.shape[0] - 256))
    return np.ascontiguousarray(m.image[y0 : y0 + 256, x0 : x0 + 256])


def main(weights: str) -> None:
    import cv2
    import numpy as np

    from lmdrepair.detect.imageio import read_image
    from lmdrepair.detect.train import import_ultralytics

    import_ultralytics(threads=2)
    from ultralytics import YOLO

    cv2.imwrite(str(HERE / "wear_tile.png"), tile_image())
    img = read_image(HERE / "wear_tile.png")
    r = YOLO(weights).predict(img, imgsz=256, conf=0.1, iou=0.7, rect=False, device="cpu", verbose=False,
                              retina_masks=True)[0]
    masks = r.masks.data.numpy() > 0.5 if r.masks is not None else np.zeros((0, 256, 256), bool)
    ref = {"onnx_sha256": hashlib.sha256(ONNX.read_bytes()).hexdigest(), "weights": str(Path(weights).resolve()),
           "conf": 0.1, "iou": 0.7, "imgsz": 256, "image": "wear_tile.png",
           "boxes": r.boxes.xyxy.numpy().round(3).tolist(), "scores": r.boxes.conf.numpy().round(5).tolist(),
           "mask_areas_px": [int(m.sum()) for m in masks]}
    (HERE / "wear_ref.json").write_text(json.dumps(ref, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1])
