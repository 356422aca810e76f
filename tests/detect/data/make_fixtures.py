"""Regenerate the ONNX fixtures of tests/detect (needs the train extra; run once, outputs committed).

    YOLO_CONFIG_DIR=/tmp/yc python tests/detect/data/make_fixtures.py

Writes, next to this file:
* ``tiny_det.onnx`` / ``tiny_seg.onnx``: yolo11 at a tiny width (random init, the head's last convs
  shaped so boxes span a few cells, BatchNorm statistics calibrated on noise so
  that scores depend on the input), exported by ultralytics at imgsz 64, 3 classes;
* ``tiny_ref.json``: per model, ultralytics' own predictions (torch) on ``sample.png``
  (square letterbox, conf 0.01, max_det 20, NMS IoU 0.7): boxes, scores, classes, and for the
  segmenter each mask's pixel count at the original size (retina masks); plus raw output statistics;
* ``not_detector.onnx``: a valid ONNX graph (Identity on an image) that is no detector;
* ``sample.png``: an 80×64 synthetic grey image.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def sample_image() -> np.ndarray:
    rng = np.random.default_rng(7)
    y, x = np.mgrid[0:64, 0:80]
    img = 90 + 60 * np.sin(x / 9.0) * np.cos(y / 7.0) + rng.normal(0, 12, (64, 80))
    img[20:40, 30:55] += 70
    return np.clip(img, 0, 255).astype(np.uint8)


def tiny_yaml(seg: bool) -> Path:
    import ultralytics

    src = Path(ultralytics.__file__).parent / "cfg/models/11" / ("yolo11-seg.yaml" if seg else "yolo11.yaml")
    text = src.read_text().replace("nc: 80", "nc: 3")
    text = text.replace("  n: [0.50, 0.25, 1024]", "  n: [0.33, 0.0625, 128]")
    out = HERE / f"_tiny{'-seg' if seg else ''}n.yaml"
    out.write_text(text)
    return out


def main() -> None:
    import cv2
    import torch

    from lmdrepair.detect.train import import_ultralytics

    import_ultralytics(threads=2)
    from ultralytics import YOLO

    img = sample_image()
    cv2.imwrite(str(HERE / "sample.png"), img)
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    ref = {}
    for seg in (False, True):
        torch.manual_seed(0)
        name = "tiny_seg" if seg else "tiny_det"
        y = tiny_yaml(seg)
        model = YOLO(str(y))
        model.model.names = {0: "a", 1: "b", 2: "c"}
        model.model.args = {"imgsz": 64}
        # random init gives boxes far larger than the image and near-constant scores; shape the
        # last convs of the head so boxes span a few cells and scores depend on the input
        head = model.model.model[-1]
        g = torch.Generator().manual_seed(1)
        for conv in head.cv2:  # DFL logits: favour small distances, vary per side
            last = conv[-1]
            last.weight.data *= 0.5
            bins = torch.arange(head.reg_max, dtype=torch.float32)
            last.bias.data = (-0.6 * bins).repeat(4) + torch.randn(4 * head.reg_max, generator=g) * 0.5
        for conv in head.cv3:
            last = conv[-1]
            last.weight.data *= 4.0
            last.bias.data = torch.randn(last.bias.shape, generator=g) - 1.0
        # random init makes activations vanish layer by layer: calibrate the BatchNorm statistics
        # on a few images so that features (and so boxes and scores) depend on the input
        net = model.model
        for mod in net.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.reset_running_stats()
                mod.momentum = None
        net.train()
        rng = np.random.default_rng(5)
        with torch.no_grad():
            for _ in range(4):
                batch = torch.from_numpy(rng.uniform(0, 1, (8, 3, 64, 64)).astype(np.float32))
                net(batch)
        net.eval()
        pt = HERE / f"_{name}.pt"
        torch.save({"model": model.model.float(), "train_args": {"imgsz": 64, "task": model.task}}, pt)
        model = YOLO(str(pt))
        onnx_path = Path(model.export(format="onnx", imgsz=64, opset=17, simplify=False, dynamic=True, nms=False))
        shutil.move(onnx_path, HERE / f"{name}.onnx")
        r = model.predict(bgr, imgsz=64, conf=0.01, iou=0.7, max_det=20, rect=False, retina_masks=True, device="cpu",
                          verbose=False)[0]
        entry = {
            "boxes": r.boxes.xyxy.numpy().round(4).tolist(),
            "scores": r.boxes.conf.numpy().round(6).tolist(),
            "classes": r.boxes.cls.numpy().astype(int).tolist(),
            "names": ["a", "b", "c"],
            "imgsz": 64,
            "conf": 0.01,
            "max_det": 20,
        }
        if seg and r.masks is not None:
            entry["mask_pixels"] = [int(m.sum()) for m in r.masks.data.numpy()]
            entry["mask_shape"] = list(r.masks.data.shape[1:])
        ref[name] = entry
        y.unlink()
        pt.unlink()
    (HERE / "tiny_ref.json").write_text(json.dumps(ref, indent=1) + "\n")

    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 32, 32])
    yv = helper.make_tensor_value_info("out", TensorProto.FLOAT, [1, 3, 32, 32])
    g = helper.make_graph([helper.make_node("Identity", ["images"], ["out"])], "identity", [x], [yv])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.save(m, str(HERE / "not_detector.onnx"))
    for k, v in ref.items():
        print(k, len(v["scores"]), "detections")


if __name__ == "__main__":
    main()
