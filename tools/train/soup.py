"""Average the weights of checkpoints of one architecture (a "model soup"), then re-estimate BatchNorm.

    venv/bin/python tools/train/soup.py OUT.pt CALIB_IMAGES_DIR A.pt B.pt [...] [--weights 0.5,0.5] [--imgsz 224]

Fine-tuning round 2 started from round 1's weights, so both lie in one basin and their average is a
model of its own (no extra inference cost, unlike an ensemble). Averaged running statistics are not the
statistics of the averaged network, so every BatchNorm is re-estimated: the soup runs in train mode
(cumulative averages, no gradient) over letterboxed training images, then is saved in ultralytics'
checkpoint format for ``detect export``.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("images")
    ap.add_argument("ckpts", nargs="+")
    ap.add_argument("--weights", default=None, help="comma-separated mixing weights (default: equal)")
    ap.add_argument("--imgsz", type=int, default=224)
    ap.add_argument("--n-images", type=int, default=512)
    a = ap.parse_args(argv)

    import copy

    from lmdrepair.detect.train import import_ultralytics

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from onnx_to_pt import calibration_batch

    import_ultralytics(threads=2)
    import torch

    w = np.array([float(x) for x in a.weights.split(",")]) if a.weights else np.ones(len(a.ckpts))
    if len(w) != len(a.ckpts) or np.any(w < 0) or w.sum() <= 0:
        raise SystemExit("error: --weights: one non-negative weight per checkpoint")
    w = w / w.sum()
    models = []
    for p in a.ckpts:
        ck = torch.load(p, map_location="cpu", weights_only=False)
        models.append((ck.get("ema") or ck["model"]).float())
    soup = copy.deepcopy(models[0])
    states = [m.state_dict() for m in models]
    new = {}
    for k, v in states[0].items():
        if v.dtype.is_floating_point:
            new[k] = sum(float(wi) * s[k].float() for wi, s in zip(w, states))
        else:
            new[k] = v
    soup.load_state_dict(new)

    batch = calibration_batch(a.images, a.imgsz, a.n_images)
    bns = [m for m in soup.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over all batches
    soup.train()
    with torch.no_grad():
        for i in range(0, len(batch), 32):
            soup(torch.from_numpy(batch[i:i + 32]))
    soup.eval()
    ck = torch.load(a.ckpts[0], map_location="cpu", weights_only=False)
    ck.update(model=soup, ema=None, optimizer=None, updates=None, epoch=-1, date=time.strftime("%Y-%m-%dT%H:%M:%S"),
              soup={"checkpoints": [str(Path(p).resolve()) for p in a.ckpts], "weights": w.tolist(),
                    "bn_images": len(batch)})
    torch.save(ck, a.out)
    print(f"wrote {a.out}: {len(a.ckpts)} checkpoints, weights {np.round(w, 3).tolist()}, BatchNorm re-estimated on "
          f"{len(batch)} images")
    return 0


if __name__ == "__main__":
    sys.exit(main())
