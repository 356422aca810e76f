"""Tiled inference on images of any size, with cross-tile merging of boxes and masks.

The image is cut into square tiles of ``tile`` px (default: the model's ``imgsz``, i.e. the
native pixel scale the model was trained at) that overlap by at least ``overlap`` px;
the last tile of a row/column ends at the image edge. Tiles are run in batches.

Merging: two detections of the same class from different tiles are the same object when
their boxes, clipped to the region the two tiles share, overlap with IoU ≥ ``merge_iou``
(a box cut at a seam looks the same as its neighbour inside the shared strip). Such
groups (transitively, for objects over several tiles) become one detection: the union
box, the best score, and the union of the polygons. Detections of one tile are kept as
the model's NMS left them.
"""

from __future__ import annotations

import numpy as np

from lmdrepair.detect.dataset import tile_origins
from lmdrepair.detect.onnx import Detections, OnnxDetector
from lmdrepair.errors import ParameterError


def tile_grid(height: int, width: int, tile: int, overlap: int) -> np.ndarray:
    """Tile windows (T, 4) int64 ``x0 y0 x1 y1`` (px, end exclusive) covering an H×W image."""
    ys = tile_origins(height, tile, overlap)
    xs = tile_origins(width, tile, overlap)
    y0, x0 = np.meshgrid(ys, xs, indexing="ij")
    x0, y0 = x0.ravel(), y0.ravel()
    return np.stack([x0, y0, np.minimum(x0 + tile, width), np.minimum(y0 + tile, height)], 1).astype(np.int64)


def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def merge_tiles(
    dets: Detections, windows: np.ndarray, tile_of: np.ndarray, merge_iou: float = 0.5,
) -> Detections:
    """Merge detections (in image coordinates) that several overlapping tiles found.

    ``windows``: (T, 4) tile windows; ``tile_of``: (N,) tile index of each detection.
    Returns one detection per group, sorted by decreasing score.
    """
    n = len(dets)
    if n == 0:
        return dets
    b, c, t = dets.boxes, dets.classes, np.asarray(tile_of, np.int64)
    # candidate pairs: same class, different tiles, boxes that touch (cheap (N, N) bool tests)
    touch = ((b[:, None, 0] <= b[None, :, 2]) & (b[None, :, 0] <= b[:, None, 2])
             & (b[:, None, 1] <= b[None, :, 3]) & (b[None, :, 1] <= b[:, None, 3]))
    cand = np.triu(touch & (c[:, None] == c[None, :]) & (t[:, None] != t[None, :]), 1)
    ii, jj = np.nonzero(cand)
    wi, wj = windows[t[ii]].astype(np.float64), windows[t[jj]].astype(np.float64)
    s0 = np.maximum(wi[:, :2], wj[:, :2])  # shared region of the two tiles (P, 2)
    s1 = np.minimum(wi[:, 2:], wj[:, 2:])
    ok = (s1 > s0).all(1)
    ca0, ca1 = np.clip(b[ii, :2], s0, s1), np.clip(b[ii, 2:], s0, s1)  # boxes clipped to it
    cb0, cb1 = np.clip(b[jj, :2], s0, s1), np.clip(b[jj, 2:], s0, s1)
    inter = np.clip(np.minimum(ca1, cb1) - np.maximum(ca0, cb0), 0, None).prod(1)
    union = (ca1 - ca0).prod(1) + (cb1 - cb0).prod(1) - inter
    iou = inter / np.maximum(union, 1e-12)
    same = ok & (inter > 0) & (iou >= merge_iou)
    parent = np.arange(n)
    for i, j in zip(ii[same], jj[same]):
        ri, rj = _find(parent, i), _find(parent, j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([_find(parent, i) for i in range(n)])
    groups = [np.nonzero(roots == r)[0] for r in np.unique(roots)]
    boxes, scores, classes, polys = [], [], [], []
    for g in groups:
        gb = b[g]
        boxes.append([gb[:, 0].min(), gb[:, 1].min(), gb[:, 2].max(), gb[:, 3].max()])
        scores.append(dets.scores[g].max())
        classes.append(c[g[0]])
        if dets.polygons:
            polys.append(_union_polygon([dets.polygons[k] for k in g]))
    order = np.argsort(-np.asarray(scores), kind="stable")
    out = Detections(np.asarray(boxes, np.float64).reshape(-1, 4), np.asarray(scores, np.float64),
                     np.asarray(classes, np.int64), polys)
    return out.take(order)


def _union_polygon(polys: list[np.ndarray]) -> np.ndarray:
    """Outer boundary (K, 2) of the union of polygons (largest part when disjoint)."""
    polys = [p for p in polys if len(p) >= 3]
    if not polys:
        return np.zeros((0, 2))
    if len(polys) == 1:
        return polys[0]
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    u = unary_union([Polygon(p).buffer(0.5, join_style=2) for p in polys])
    if u.geom_type == "MultiPolygon":
        u = max(u.geoms, key=lambda g: g.area)
    u = u.simplify(0.5)
    return np.asarray(u.exterior.coords, np.float64)[:-1]


def predict_tiled(
    det: OnnxDetector, img: np.ndarray, tile: int | None = None, overlap: int | None = None,
    conf: float = 0.25, iou: float = 0.7, merge_iou: float = 0.5, max_det: int = 3000,
) -> Detections:
    """Detect in an (H, W, 3) uint8 image of any size by tiles; returns merged detections (image px).

    ``tile`` defaults to the model's ``imgsz`` (no rescaling), ``overlap`` to a quarter tile.
    An image no larger than one tile is run as a single letterboxed tile.
    """
    tile = int(tile or det.imgsz)
    overlap = int(tile // 4 if overlap is None else overlap)
    if tile < 16 or not 0 <= overlap < tile:
        raise ParameterError(f"--tile {tile} / --overlap {overlap}: need tile >= 16 and 0 <= overlap < tile")
    H, W = img.shape[:2]
    windows = tile_grid(H, W, tile, overlap)
    crops = [img[y0:y1, x0:x1] for x0, y0, x1, y1 in windows]
    per_tile = det.predict_batch(crops, conf, iou)
    boxes, scores, classes, polys, tile_of = [], [], [], [], []
    for k, (d, (x0, y0, _, _)) in enumerate(zip(per_tile, windows)):
        boxes.append(d.boxes + [x0, y0, x0, y0])
        scores.append(d.scores)
        classes.append(d.classes)
        tile_of.append(np.full(len(d), k, np.int64))
        polys += [p + [x0, y0] for p in d.polygons]
    all_d = Detections(np.concatenate(boxes), np.concatenate(scores), np.concatenate(classes), polys)
    if len(windows) == 1:
        return all_d.take(np.argsort(-all_d.scores, kind="stable")[:max_det])
    merged = merge_tiles(all_d, windows, np.concatenate(tile_of), merge_iou)
    return merged.take(np.arange(min(len(merged), max_det)))
