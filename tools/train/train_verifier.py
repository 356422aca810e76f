"""Train the wear verifier (second stage) on harvested crops and export it to ONNX.

    $TRAIN_DIR/venv/bin/python tools/train/train_verifier.py TRAIN.npz [TRAIN2.npz ...] --val VAL.npz --out wear-verify.onnx
        [--epochs 24] [--batch 128] [--threads 2] [--seed 0]

TRAIN/VAL: ``tools/train/verify_harvest.py`` outputs (label -1 is left out). A small CNN over
the 64-px crop (four conv blocks, global average + max pooling) joined with the box-size
features, one logit; class-balanced binary cross-entropy, AdamW with a cosine schedule, flips
and mild brightness/contrast jitter. The schedule is fixed: the last epoch is exported (no
choice on validation, which only reports). Needs torch (the training venv); the exported
model runs with onnxruntime alone (``lmdrepair.detect.verify.BoxVerifier``).
Prints one JSON line per epoch (loss; validation AUC and, at 0.5, the share of damage kept
and of other boxes dropped) and writes ``OUT`` plus ``OUT.json`` (the training record).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def auc(y: np.ndarray, p: np.ndarray) -> float:
    """Area under the ROC curve (rank statistic; ties count half)."""
    from scipy.stats import rankdata

    r = rankdata(p)
    n1, n0 = int((y == 1).sum()), int((y == 0).sum())
    return float((r[y == 1].sum() - n1 * (n1 + 1) / 2) / max(n1 * n0, 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("train", nargs="+")
    ap.add_argument("--val", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=24)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=2e-3)
    a = ap.parse_args()

    import torch
    from torch import nn

    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)

    def load(paths):
        parts = []
        for path in paths:
            z = np.load(path)
            k = z["label"] >= 0
            parts.append((z["crops"][k], z["features"][k], z["label"][k].astype(np.float32), z["source"][k]))
        return [np.concatenate([p[i] for p in parts]) for i in range(4)]

    xc, xf, y, _ = load(a.train)
    vc, vf, vy, vsrc = load([a.val])
    vdet = vsrc == 0  # the detector's own boxes: what the verifier meets at run time

    class Verifier(nn.Module):
        def __init__(self):
            super().__init__()
            chans = [3, 24, 48, 64, 96]
            layers = []
            for i in range(4):
                layers += [nn.Conv2d(chans[i], chans[i + 1], 3, padding=1, bias=False), nn.BatchNorm2d(chans[i + 1]),
                           nn.ReLU(inplace=True)]
                if i < 3:
                    layers.append(nn.MaxPool2d(2))
            self.conv = nn.Sequential(*layers)
            self.feat = nn.Sequential(nn.Linear(4, 16), nn.ReLU(inplace=True))
            self.head = nn.Sequential(nn.Linear(2 * 96 + 16, 64), nn.ReLU(inplace=True), nn.Dropout(0.2),
                                      nn.Linear(64, 1))

        def forward(self, crops, features):
            h = self.conv(crops)
            h = torch.cat([h.mean((2, 3)), h.amax((2, 3)), self.feat(features)], 1)
            return self.head(h)

    class Exported(nn.Module):  # probability out, for onnxruntime
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, crops, features):
            return torch.sigmoid(self.m(crops, features))

    model = Verifier()
    opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=1e-4)
    steps = a.epochs * int(np.ceil(len(y) / a.batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=steps, pct_start=0.1)
    pos_weight = torch.tensor([(y == 0).sum() / max((y == 1).sum(), 1)], dtype=torch.float32)
    lossf = nn.BCEWithLogitsLoss(pos_weight=pos_weight)

    def blob(c):
        return torch.from_numpy(np.ascontiguousarray(c.transpose(0, 3, 1, 2), dtype=np.float32) / 255.0)

    def predict(c, f):
        model.eval()
        out = []
        with torch.no_grad():
            for i in range(0, len(c), 512):
                out.append(torch.sigmoid(model(blob(c[i:i + 512]), torch.from_numpy(f[i:i + 512]))).numpy().ravel())
        return np.concatenate(out)

    t0 = time.time()
    log = []
    for ep in range(a.epochs):
        model.train()
        order = rng.permutation(len(y))
        tot = 0.0
        for i in range(0, len(order), a.batch):
            idx = order[i:i + a.batch]
            c = xc[idx].copy()
            # flips: damage and nuisances have no preferred side (the light's azimuth varies per map)
            fl = rng.random(len(idx)) < 0.5
            c[fl] = c[fl, :, ::-1]
            fu = rng.random(len(idx)) < 0.5
            c[fu] = c[fu, ::-1]
            cb = blob(c)
            gain = torch.from_numpy(rng.uniform(0.85, 1.15, (len(idx), 1, 1, 1)).astype(np.float32))
            bias = torch.from_numpy(rng.uniform(-0.06, 0.06, (len(idx), 1, 1, 1)).astype(np.float32))
            cb = (cb * gain + bias).clamp(0, 1)
            opt.zero_grad()
            loss = lossf(model(cb, torch.from_numpy(xf[idx])).ravel(), torch.from_numpy(y[idx]))
            loss.backward()
            opt.step()
            sched.step()
            tot += float(loss.detach()) * len(idx)
        p = predict(vc[vdet], vf[vdet])
        yy = vy[vdet]
        row = {"epoch": ep + 1, "loss": round(tot / len(y), 4), "val_auc": round(auc(yy, p), 4),
               "val_damage_kept_at_0.5": round(float((p[yy == 1] >= 0.5).mean()), 4),
               "val_other_dropped_at_0.5": round(float((p[yy == 0] < 0.5).mean()), 4),
               "minutes": round((time.time() - t0) / 60, 2)}
        log.append(row)
        print(json.dumps(row), flush=True)

    model.eval()
    exp = Exported(model)
    dummy = (torch.zeros(2, 3, 64, 64), torch.zeros(2, 4))
    torch.onnx.export(exp, dummy, a.out, input_names=["crops", "features"], output_names=["prob"],
                      dynamic_axes={"crops": {0: "n"}, "features": {0: "n"}, "prob": {0: "n"}}, opset_version=17,
                      dynamo=False)
    rec = {"train": a.train, "val": a.val, "train_crops": int(len(y)), "train_damage": int((y == 1).sum()),
           "val_detector_boxes": int(vdet.sum()), "epochs": a.epochs, "batch": a.batch, "lr": a.lr, "seed": a.seed,
           "threads": a.threads, "wall_time_min": round((time.time() - t0) / 60, 2),
           "torch": torch.__version__, "log": log}
    with open(a.out + ".json", "w") as fh:
        fh.write(json.dumps(rec, indent=1) + "\n")
    print("wrote", a.out)


if __name__ == "__main__":
    main()
