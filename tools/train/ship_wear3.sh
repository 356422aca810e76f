#!/bin/bash
# Ship wear round 3 (train_wear3.sh: fine-tuned on clean + nuisance maps): export and check, choose the
# operating threshold on VALIDATION maps only (clean, damaged + nuisances, sound + nuisances), test reference,
# tests. The test sets are evaluated by eval_wear3.sh, once.
#   tools/train/ship_wear3.sh [weights.pt]      (default $TRAIN_DIR/runs/wear3/weights/best.pt)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR"
W=${1:-runs/wear3/weights/best.pt}
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config
M=$REPO/src/lmdrepair/models/wear.onnx
L=$REPO/.venv/bin/lmdrepair
mkdir -p exports eval
cp "$W" exports/wear-r3.pt
# exported beside the weights, then copied in (the export reads its own card back: it may not overwrite the shipped one)
venv/bin/lmdrepair detect export exports/wear-r3.pt --out exports/wear-r3.onnx --sample-dir data/wear-seg3/images/val \
  --n-samples 32 --card px_per_mm=3.0 --card tile=256 --card overlap=64 --card conf=0.25
cp exports/wear-r3.onnx "$M"
cp exports/wear-r3.json "${M%.onnx}.json"
for s in wear-val-maps wear-nuis-val/damaged wear-nuis-val/sound; do
  n=$(echo $s | tr / -); rm -rf eval/r3-$n
  $L detect val data/$s --model wear --out eval/r3-$n > eval/r3-$n.txt
done
"$REPO/.venv/bin/python" - "$M" eval <<'PY'
import json, sys
from pathlib import Path
card, ev = Path(sys.argv[1]).with_suffix(".json"), Path(sys.argv[2])
clean, dam, sound = (json.loads((ev / f"r3-{k}/metrics.json").read_text())
                     for k in ("wear-val-maps", "wear-nuis-val-damaged", "wear-nuis-val-sound"))
n_sound = sound["images"]
rows = []
for c, d, s in zip(clean["threshold_sweep"], dam["threshold_sweep"], sound["threshold_sweep"]):
    assert c["conf"] == d["conf"] == s["conf"]
    n_gt = clean["instances"] + dam["instances"]
    found = n_gt - c["missed"] - d["missed"]
    fp = c["false_positives"] + d["false_positives"]
    prec = found / max(found + fp, 1)
    rec = found / n_gt
    rows.append({"conf": c["conf"], "recall": rec, "f1": 2 * prec * rec / max(prec + rec, 1e-12),
                 "sound_fp_per_map": s["false_positives"] / n_sound})
# the issue's floors, on validation: <= 0.1 false positives per sound map, recall >= 0.95 on damaged maps;
# among thresholds meeting both, the best F1 on the damaged maps; else the lowest sound FP rate with recall >= 0.95
ok = [r for r in rows if r["sound_fp_per_map"] <= 0.1 and r["recall"] >= 0.95]
if ok:
    pick = max(ok, key=lambda r: (r["f1"], r["conf"]))
else:
    pick = min([r for r in rows if r["recall"] >= 0.95] or rows, key=lambda r: (r["sound_fp_per_map"], -r["f1"]))
meta = json.loads(card.read_text())
meta["conf"] = pick["conf"]
meta["conf_chosen_on"] = (f"validation maps: {clean['images']} clean (seeds 200000-), {dam['images']} damaged + nuisances "
                          f"(210000-), {n_sound} sound + nuisances (220000-), 3 px/mm: best F1 on the damaged maps among "
                          "thresholds with <= 0.1 false positives per sound map and recall >= 0.95 "
                          f"(chosen {pick['conf']}: recall {pick['recall']:.3f}, sound FP/map {pick['sound_fp_per_map']:.3f})")
card.write_text(json.dumps(meta, indent=1) + "\n")
(ev / "r3-threshold.json").write_text(json.dumps({"pick": pick, "sweep": rows}, indent=1) + "\n")
print("operating threshold", pick)
PY
nice -n 5 venv/bin/python "$REPO/tests/detect/data/make_wear_ref.py" exports/wear-r3.pt
cd "$REPO"
timeout 900 .venv/bin/python -m pytest tests/detect tests/inspect -q | tail -2
