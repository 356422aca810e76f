"""Choose the wear verifier's ``min_prob`` (and the detector threshold beside it) on VALIDATION crops.

    .venv/bin/python tools/train/verify_choose.py VERIFIER.onnx VAL.npz [VAL2.npz ...] --instances clean=182 damaged=147 ...

VAL.npz: ``verify_harvest.py`` on the validation map sets (``--gt-jitter 0``); each set is named by
its folder and classed by ``--kinds`` (``sound`` sets give false positives per map, the others
recall and F1). For every (detector threshold, min_prob) pair the kept boxes are those of the
harvest pass at or below the threshold with score >= threshold and probability >= min_prob —
an approximation of merging after thresholding, confirmed afterwards with ``lmdrepair detect
val`` on the same maps. Rule, fixed before any test set was run: among pairs with <= 0.1
false positives per sound map (the issue's floor) and recall >= 0.95, the best F1; where none
reaches 0.95, the highest recall among those <= 0.1 (ties: best F1); where no pair holds 0.1,
the lowest sound false-positive rate among pairs within 0.005 of the best recall. Prints the table of the best pairs per min_prob
(``--all``: every pair) and one JSON line with the pick.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("verifier")
    ap.add_argument("val", nargs="+")
    ap.add_argument("--instances", nargs="+", required=True, help="SET_SUBSTRING=N true instances of each "
                    "damaged/clean set (sets not listed are sound)")
    ap.add_argument("--max-fp", type=float, default=0.1)
    ap.add_argument("--min-recall", type=float, default=0.95)
    ap.add_argument("--all", action="store_true", help="print every (min_prob, conf) pair, not only the best per min_prob")
    a = ap.parse_args()

    from lmdrepair.detect.verify import BoxVerifier

    cols = {k: [] for k in ("crops", "features", "label", "score", "conf", "map")}
    sets, set_of_map, n_maps = [], [], 0
    for path in a.val:  # several harvests: their maps and sets numbered on
        z = np.load(path)
        det = z["source"] == 0
        for k in cols:
            cols[k].append(z[k][det] + (n_maps if k == "map" else 0))
        set_of_map.append(z["set_of"] + len(sets))
        sets += [str(s) for s in z["sets"]]
        n_maps += len(z["maps"])
    crops, feats, label, score, conf, mp = (np.concatenate(cols[k]) for k in cols)
    set_of_map = np.concatenate(set_of_map)
    prob = BoxVerifier(a.verifier, 0.5).crop_probabilities(crops, feats)
    n_inst = {}
    for kv in a.instances:
        k, v = kv.split("=")
        n_inst[k] = int(v)
    kind = {}
    for s in sets:
        hit = [k for k in n_inst if k in s]
        kind[s] = ("damaged", n_inst[hit[0]]) if hit else ("sound", 0)
    maps_per_set = np.bincount(set_of_map, minlength=len(sets))
    box_set = set_of_map[mp]
    passes = np.unique(conf)
    n_gt = sum(n for k, n in kind.values() if k == "damaged")
    n_sound = sum(int(maps_per_set[i]) for i, s in enumerate(sets) if kind[s][0] == "sound")
    rows = []
    for v in [0.0] + list(np.round(np.arange(0.05, 1.0, 0.05), 2)):
        for t in np.round(np.arange(0.1, 0.9, 0.02), 2):
            src = passes[passes <= t + 1e-9].max()
            keep = (conf == src) & (score >= t) & (prob >= v)
            sound = np.isin(box_set, [i for i, s in enumerate(sets) if kind[s][0] == "sound"])
            found = int((keep & ~sound & (label == 1)).sum())
            fp = int((keep & ~sound & (label != 1)).sum())
            sfp = int((keep & sound).sum())
            p, r = found / max(found + fp, 1), found / n_gt
            rows.append({"min_prob": float(v), "conf": float(t), "recall": r, "precision": p,
                         "f1": 2 * p * r / max(p + r, 1e-12), "sound_fp_per_map": sfp / max(n_sound, 1)})
    quiet = [r for r in rows if r["sound_fp_per_map"] <= a.max_fp]
    ok = [r for r in quiet if r["recall"] >= a.min_recall]
    if ok:
        pick = max(ok, key=lambda r: (r["f1"], r["conf"]))
    elif quiet:  # the false-positive floor holds, the recall floor cannot: the most recall under it
        pick = max(quiet, key=lambda r: (round(r["recall"], 6), r["f1"], r["conf"]))
    else:
        bar = max(r["recall"] for r in rows) - 0.005
        pick = min([r for r in rows if r["recall"] >= bar - 1e-12],
                   key=lambda r: (r["sound_fp_per_map"], -r["f1"], -r["conf"]))
    print("| min_prob | conf | recall % | precision % | F1 % | sound FP/map |")
    print("|---:|---:|---:|---:|---:|---:|")
    for v in sorted({r["min_prob"] for r in rows}):
        at = [r for r in rows if r["min_prob"] == v]
        for r in at if a.all else [max(at, key=lambda r: (r["f1"], r["conf"]))]:
            print(f"| {v:.2f} | {r['conf']:.2f} | {100 * r['recall']:.1f} | {100 * r['precision']:.1f} | "
                  f"{100 * r['f1']:.1f} | {r['sound_fp_per_map']:.3f} |")
    print(json.dumps({"pick": pick, "sets": {s: kind[s][0] for s in sets}, "sound_maps": n_sound,
                      "instances": n_gt}))


if __name__ == "__main__":
    main()
