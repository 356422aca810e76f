"""Whole-map prediction (scale, seam) and map-level validation, with a stand-in blob detector."""

import json

import cv2
import numpy as np
import pytest

from lmdrepair.detect.mapval import load_map_truth, validate_maps
from lmdrepair.detect.tiling import predict_map
from lmdrepair.errors import InputError


def _map(rects, h=120, w=300):
    img = np.zeros((h, w, 3), np.uint8)
    for x1, y1, x2, y2 in rects:
        img[y1:y2, x1:x2] = 255
    return img


def test_defect_across_the_seam_comes_out_once_and_wraps(blob):
    img = _map([(270, 40, 300, 70), (0, 40, 25, 70)])  # one defect, cut by the seam
    d = predict_map(blob(), img, full_turn=True)
    assert len(d) == 1
    np.testing.assert_allclose(d.boxes[0], [270, 40, 325, 70])
    # without the full-turn flag the two pieces stay apart
    assert len(predict_map(blob(), img, full_turn=False)) == 2


def test_band_round_the_whole_turn_is_one_turn_long(blob):
    d = predict_map(blob(), _map([(0, 50, 300, 60)]), full_turn=True)
    assert len(d) == 1
    np.testing.assert_allclose(d.boxes[0], [0, 50, 300, 60])


def test_map_is_resampled_to_the_model_scale_and_back(blob):
    det = blob()
    det.px_per_mm = 2.0  # model scale: half the map's 4 px/mm
    d = predict_map(det, _map([(100, 40, 160, 80)]), px_per_mm=4.0)
    assert len(d) == 1
    np.testing.assert_allclose(d.boxes[0], [100, 40, 160, 80], atol=2.0)


def _mask_folder(tmp_path, maps):
    for sub in ("images", "masks", "truth"):
        (tmp_path / sub).mkdir(parents=True)
    for k, rects in enumerate(maps):
        img, lab = _map(rects), np.zeros((120, 300), np.uint16)
        for i, (x1, y1, x2, y2) in enumerate(rects):
            lab[y1:y2, x1:x2] = i + 1
        cv2.imwrite(str(tmp_path / "images" / f"m{k}.png"), img)
        cv2.imwrite(str(tmp_path / "masks" / f"m{k}.png"), lab)
        truth = {"px_per_mm": 1.0, "radius_mm": 300 / (2 * np.pi), "width_px": 300, "height_px": 120,
                 "defects": [{"id": i, "kind": "wear" if i % 2 == 0 else "ring"} for i in range(len(rects))]}
        (tmp_path / "truth" / f"m{k}.json").write_text(json.dumps(truth))
    return tmp_path


def test_validate_maps_perfect_detector_scores_one(tmp_path, blob):
    src = _mask_folder(tmp_path / "maps", [[(20, 10, 60, 50), (0, 80, 300, 90)], [(150, 30, 230, 70)]])
    m = validate_maps(blob(), src, tmp_path / "eval")
    assert m["images"] == 2 and m["instances"] == 3
    assert m["recall"] == 1.0 and m["precision"] == 1.0
    assert m["map50"] == pytest.approx(1.0)
    assert m["per_kind_recall"]["ring"] == {"instances": 1, "found": 1, "recall": 1.0}
    assert m["mask_iou_mean"] > 0.9
    written = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert written["map50"] == m["map50"]
    assert (tmp_path / "eval" / "maps" / "m0.png").is_file()


def test_validate_maps_counts_a_missed_defect(tmp_path, blob):
    src = _mask_folder(tmp_path / "maps", [[(20, 10, 60, 50)]])
    lab = np.zeros((120, 300), np.uint16)
    lab[10:50, 20:60] = 1
    lab[90:100, 100:120] = 2  # truth the image does not show: the detector cannot find it
    cv2.imwrite(str(src / "masks" / "m0.png"), lab)
    m = validate_maps(blob(), src)
    assert m["recall"] == pytest.approx(0.5)


def test_map_without_mask_is_named(tmp_path, blob):
    src = _mask_folder(tmp_path / "maps", [[(20, 10, 60, 50)]])
    (src / "masks" / "m0.png").unlink()
    with pytest.raises(InputError, match="m0.png: image has no mask"):
        validate_maps(blob(), src)


def test_garbled_truth_is_named(tmp_path):
    src = _mask_folder(tmp_path / "maps", [[(20, 10, 60, 50)]])
    (src / "truth" / "m0.json").write_text("{not json")
    with pytest.raises(InputError, match="m0.json: garbled map truth"):
        load_map_truth(src / "images" / "m0.png", src / "masks", src / "truth")
