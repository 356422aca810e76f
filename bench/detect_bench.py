"""ONNX inference time of the NEU-DET detector on one 2362×5120 stitched map (thesis case 1), 2 threads.

    python bench/detect_bench.py [--model neu-det] [--threads 2] [--repeat 3] [--tile N ...] [--overlap N]

The map is synthetic (seeded grey texture with scratches and pits); the time covers tiling,
letterboxing, onnxruntime, decoding, NMS and cross-tile merging — what `lmdrepair detect
predict` does after reading the file. Floor (issue 4): ≤ 2 s.

``--tile`` is in map pixels; each tile is letterboxed to the model size (224 for neu-det),
so ``--tile 224`` runs at the native pixel scale the model was trained at and ``--tile 448``
at half scale (4× fewer network pixels). Default: both. One JSON line per setting, with the
median and all timings, and the load average (the 2 cores are shared).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np


def synthetic_map(h: int = 2362, w: int = 5120, seed: int = 0) -> np.ndarray:
    """Grey (H, W, 3) uint8 surface map: low-frequency shading, grain, scratches and pits."""
    import cv2

    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.normal(0, 1, (h // 64 + 1, w // 64 + 1)).astype(np.float32), (w, h),
                      interpolation=cv2.INTER_CUBIC)
    img = 120 + 25 * base + rng.normal(0, 10, (h, w)).astype(np.float32)
    for _ in range(40):  # scratches
        x, y = rng.integers(0, w), rng.integers(0, h)
        cv2.line(img, (int(x), int(y)), (int(x + rng.integers(-300, 300)), int(y + rng.integers(-40, 40))),
                 float(rng.uniform(30, 80)), int(rng.integers(1, 4)))
    for _ in range(60):  # pits and patches
        cv2.circle(img, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(3, 30)),
                   float(rng.uniform(20, 90)), -1)
    g = np.clip(img, 0, 255).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="neu-det")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tile", type=int, nargs="*", default=None, help="tile sizes, map px (default: imgsz, 2*imgsz)")
    ap.add_argument("--overlap", type=int, default=None)
    ap.add_argument("--conf", type=float, default=0.25)
    a = ap.parse_args()

    from lmdrepair.detect import registry
    from lmdrepair.detect.tiling import predict_tiled, tile_grid

    det = registry.load(a.model, threads=a.threads)
    img = synthetic_map()
    for tile in a.tile or [det.imgsz, 2 * det.imgsz]:
        overlap = (det.overlap if tile == det.tile else tile // 4) if a.overlap is None else a.overlap
        predict_tiled(det, img[:600, :600], tile, overlap, a.conf)  # warm-up
        times, n = [], 0
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            d = predict_tiled(det, img, tile, overlap, a.conf)
            times.append(time.perf_counter() - t0)
            n = len(d)
        print(json.dumps({
            "bench": "detect_map_2362x5120", "model": str(det.path), "threads": a.threads, "tile": tile,
            "scale": round(det.imgsz / tile, 3), "overlap": overlap,
            "tiles": int(len(tile_grid(*img.shape[:2], tile, overlap))), "detections": n,
            "median_s": round(statistics.median(times), 3), "times_s": [round(t, 3) for t in times],
            "floor_s": 2.0, "loadavg": [round(v, 2) for v in os.getloadavg()], "cpu_count": os.cpu_count(),
        }), flush=True)


if __name__ == "__main__":
    main()
