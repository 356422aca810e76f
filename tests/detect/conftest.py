"""Shared fixtures of the detection tests (tiny files under data/)."""

from pathlib import Path

import numpy as np
import pytest

from lmdrepair.detect.onnx import Detections

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def data_dir() -> Path:
    return DATA


VOC = """<annotation><filename>{name}.jpg</filename><size><width>{w}</width><height>{h}</height><depth>1</depth></size>
{objects}</annotation>"""
OBJ = "<object><name>{cls}</name><bndbox><xmin>{x1}</xmin><ymin>{y1}</ymin><xmax>{x2}</xmax><ymax>{y2}</ymax></bndbox></object>"


def write_voc(folder: Path, name: str, w: int, h: int, objects: list[tuple]) -> None:
    """Write ``annotations/<name>.xml`` with objects ``(cls, x1, y1, x2, y2)``."""
    (folder / "annotations").mkdir(parents=True, exist_ok=True)
    objs = "".join(OBJ.format(cls=c, x1=a, y1=b, x2=d, y2=e) for c, a, b, d, e in objects)
    (folder / "annotations" / f"{name}.xml").write_text(VOC.format(name=name, w=w, h=h, objects=objs))


class BlobDetector:
    """Stand-in for OnnxDetector: every bright connected blob of a tile is one detection (class 0),
    its box clipped to the tile as a real detector's would be, with its contour as polygon."""

    imgsz = 64
    names = ["damage"]
    # operating point, as a shipped model card gives it (see OnnxDetector)
    px_per_mm = None
    tile = 64
    tile_imgsz = 64
    overlap = 16
    conf = 0.25
    iou = 0.7
    path = "blob-detector"

    def predict_batch(self, imgs, conf=0.25, iou=0.7, max_det=300, size=None):
        import cv2

        out = []
        for im in imgs:
            m = (im[..., 0] > 128).astype(np.uint8)
            n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=4)
            boxes = np.array([[s[0], s[1], s[0] + s[2], s[1] + s[3]] for s in stats[1:]], float).reshape(-1, 4)
            polys = []
            for k in range(1, n):
                cnts, _ = cv2.findContours((lab == k).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                polys.append(cnts[0].reshape(-1, 2).astype(float))
            out.append(Detections(boxes, np.full(len(boxes), 0.9), np.zeros(len(boxes), np.int64), polys))
        return out


@pytest.fixture(scope="session")
def blob():
    """The :class:`BlobDetector` class (tests make instances and may change their operating point)."""
    return BlobDetector
