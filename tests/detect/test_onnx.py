"""ONNX inference (onnxruntime alone) matches the reference ultralytics/torch gave at export."""

import json

import numpy as np
import pytest

from lmdrepair.detect.imageio import read_image
from lmdrepair.detect.onnx import OnnxDetector, decode, letterbox, nms
from lmdrepair.detect.tiling import predict_tiled


@pytest.mark.parametrize("name", ["tiny_det", "tiny_seg"])
def test_matches_torch_reference(data_dir, name):
    ref = json.loads((data_dir / "tiny_ref.json").read_text())[name]
    det = OnnxDetector(data_dir / f"{name}.onnx", threads=1)
    assert det.names == ref["names"] and det.imgsz == ref["imgsz"]
    assert det.task == ("segment" if name == "tiny_seg" else "detect")
    d = det.predict_image(read_image(data_dir / "sample.png"), conf=ref["conf"], max_det=ref["max_det"],
                          keep_masks=True)
    assert len(d) == len(ref["scores"]) > 0
    np.testing.assert_allclose(d.boxes, ref["boxes"], atol=1.0)
    np.testing.assert_allclose(d.scores, ref["scores"], atol=0.01)
    assert d.classes.tolist() == ref["classes"]
    if name == "tiny_seg":
        # mask pixel counts vs torch (retina masks at the original size)
        assert d.masks.shape == (len(d), *ref["mask_shape"])
        for m, px in zip(d.masks, ref["mask_pixels"]):
            assert abs(int(m.sum()) - px) <= 2 + 0.02 * px
        assert all(len(p) >= 3 for p in d.polygons)


def test_letterbox_geometry():
    img = np.zeros((64, 80, 3), np.uint8)
    out, gain, pad = letterbox(img, 64)
    assert out.shape == (64, 64, 3)
    assert gain == (0.8, 51 / 64) and pad == (0, 6)  # 80x64 → 64x51, 6.5 px pad → 6 above, 7 below
    assert out[0, 0, 0] == 114 and out[32, 32, 0] == 0


def test_decode_and_nms_by_hand():
    # 3 anchors, 2 classes: two overlapping class-0 boxes and one class-1 box on top of them
    pred = np.array([
        [10, 10.5, 30],  # xc
        [10, 10, 10],  # yc
        [8, 8, 8],  # w
        [8, 8, 8],  # h
        [0.9, 0.8, 0.1],  # class 0
        [0.0, 0.1, 0.7],  # class 1
    ])
    boxes, scores, cls, coeffs = decode(pred, nc=2, conf=0.25, iou=0.5)
    assert scores.tolist() == [0.9, 0.7] and cls.tolist() == [0, 1]
    np.testing.assert_allclose(boxes[0], [6, 6, 14, 14])
    assert coeffs.shape == (2, 0)
    assert nms(np.array([[0, 0, 1, 1.0]] * 3), np.array([0.5, 0.5, 0.5]), 0.5).tolist() == [0]


def test_tiled_predict_with_onnx_runs_on_big_image(data_dir):
    det = OnnxDetector(data_dir / "tiny_det.onnx", threads=1)
    img = np.tile(read_image(data_dir / "sample.png"), (3, 4, 1))  # 192 x 320
    d = predict_tiled(det, img, conf=0.01)
    assert d.boxes.shape[1] == 4 and np.all(d.boxes[:, 2] <= 320) and np.all(d.boxes[:, 3] <= 192)
    assert np.all(np.diff(d.scores) <= 0)
