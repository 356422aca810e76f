#!/bin/bash
# Export the wear segmenter (round 2: fine-tuned), choose its operating threshold on validation maps, ship it,
# make the test reference, and evaluate it on fresh seeded virtual-cell maps.
#   tools/train/ship_wear.sh [weights.pt]      (default $TRAIN_DIR/runs/wear/weights/best.pt)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR"
W=${1:-runs/wear2/weights/best.pt}
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config
M=$REPO/src/lmdrepair/models/wear.onnx
L=$REPO/.venv/bin/lmdrepair
mkdir -p exports eval
cp "$W" exports/wear.pt
nice -n 5 venv/bin/lmdrepair detect export exports/wear.pt --out "$M" --sample-dir data/wear-seg/images/val \
  --n-samples 32 --card px_per_mm=3.0 --card tile=256 --card overlap=64 --card conf=0.25
# validation maps (seeds never used in training): choose the threshold of best F1 with recall >= 0.97
[ -d data/wear-val-maps ] || $L sim map-set -o data/wear-val-maps --count 80 --seed 200000 --px-per-mm 3.0
rm -rf eval/wear-val && $L detect val data/wear-val-maps --model wear --out eval/wear-val | tee eval/wear-val.txt
"$REPO/.venv/bin/python" - "$M" eval/wear-val/metrics.json <<'PY'
import json, sys
from pathlib import Path
from lmdrepair.detect.mapval import choose_threshold
card, metrics = Path(sys.argv[1]).with_suffix(".json"), json.loads(Path(sys.argv[2]).read_text())
meta = json.loads(card.read_text())
meta["conf"] = choose_threshold(metrics["threshold_sweep"], min_recall=0.97)
meta["conf_chosen_on"] = ("80 validation maps, seeds 200000-200079, 3 px/mm: best F1 among thresholds with "
                         "recall >= 0.97, or within 0.5 points of the best recall when none reaches it")
card.write_text(json.dumps(meta, indent=1) + "\n")
print("operating threshold", meta["conf"])
PY
nice -n 5 venv/bin/python "$REPO/tests/detect/data/make_wear_ref.py" exports/wear.pt
# fresh test sets: maps at the model's 3 px/mm, and at the thesis's 6.08 px/mm (resampled by localize)
[ -d data/wear-test-maps ] || $L sim map-set -o data/wear-test-maps --count 150 --seed 300000 --px-per-mm 3.0
[ -d data/wear-test-maps-608 ] || $L sim map-set -o data/wear-test-maps-608 --count 60 --seed 400000 --px-per-mm 6.08
for s in wear-test-maps wear-test-maps-608; do
  rm -rf eval/$s && $L detect val data/$s --model wear --out eval/$s | tee eval/$s.txt
done
cd "$REPO"
timeout 600 .venv/bin/python -m pytest tests/detect tests/inspect -q | tail -2
.venv/bin/python bench/detect_bench.py --wear --repeat 3 | tee "$TRAIN_DIR/eval/bench-wear.jsonl"
