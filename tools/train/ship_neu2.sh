#!/bin/bash
# Ship NEU-DET round 2 (train_neu_ft.sh): export, choose the operating point on the VALIDATION split
# (NMS IoU, per-class thresholds, tile size), test reference, tests, then the test split ONCE, bench.
#   tools/train/ship_neu2.sh [weights.pt]      (default $TRAIN_DIR/runs/neu-ft/weights/best.pt)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
NEU=${NEU_DET:-/work/shared/datasets/neu-det}
cd "$TRAIN_DIR"
W=${1:-runs/neu-ft/weights/best.pt}
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config
M=$REPO/src/lmdrepair/models/neu-det.onnx
L=$REPO/.venv/bin/lmdrepair
mkdir -p exports eval
cp "$W" exports/neu-det-r2.pt
venv/bin/lmdrepair detect export exports/neu-det-r2.pt --out "$M" --sample-dir data/neu-det/images/val \
  --n-samples 48 --card conf=0.25
# operating point, on the validation split only: NMS IoU 0.7 (ultralytics) or 0.5, then per-class best-F1 thresholds
for iou in 0.7 0.6 0.5; do
  rm -rf eval/neu2-val-iou$iou
  $L detect val data/neu-det/data.yaml --split val --model neu-det --iou $iou --out eval/neu2-val-iou$iou > eval/neu2-val-iou$iou.txt
done
"$REPO/.venv/bin/python" - "$M" eval <<'PY'
import json, sys
from pathlib import Path
card, ev = Path(sys.argv[1]).with_suffix(".json"), Path(sys.argv[2])
runs = {iou: json.loads((ev / f"neu2-val-iou{iou}/metrics.json").read_text()) for iou in ("0.7", "0.6", "0.5")}
best = max(runs, key=lambda k: (runs[k]["map50"], k))
meta = json.loads(card.read_text())
meta["iou"] = float(best)
meta["class_conf"] = {n: round(c["best_f1_conf"], 3) for n, c in runs[best]["per_class"].items()}
meta["operating_point_chosen_on"] = ("validation split (325 images): NMS IoU of best mAP@0.5 among 0.7/0.6/0.5 "
                                     f"({', '.join(f'{k}: {100 * v['map50']:.1f}' for k, v in runs.items())}); "
                                     "per class the score threshold of best F1 at IoU 0.5")
# 640-px tiles at the model's own pixel scale (see docs/models.md: mosaics of validation images)
meta.update(tile=640, overlap=64, tile_imgsz=640)
card.write_text(json.dumps(meta, indent=1) + "\n")
print("iou", best, "class_conf", meta["class_conf"])
PY
nice -n 5 venv/bin/python "$REPO/tests/detect/data/make_neu_ref.py" exports/neu-det-r2.pt \
  data/neu-det/images/test/crazing_105.jpg data/neu-det/images/test/patches_107.jpg data/neu-det/images/test/scratches_103.jpg
rm -rf eval/neu2-val && $L detect val data/neu-det/data.yaml --split val --model neu-det --out eval/neu2-val | tee eval/neu2-val.txt
# the held-out test split in NEU-DET layout: looked at once, here
if [ ! -d data/neu-det-test-voc ]; then
  mkdir -p data/neu-det-test-voc.tmp/{images,annotations}
  for f in data/neu-det/images/test/*.jpg; do s=$(basename "$f" .jpg)
    cp "$NEU/images/$s.jpg" data/neu-det-test-voc.tmp/images/; cp "$NEU/annotations/$s.xml" data/neu-det-test-voc.tmp/annotations/
  done
  mv data/neu-det-test-voc.tmp data/neu-det-test-voc
fi
rm -rf eval/neu2-test && $L detect val data/neu-det-test-voc --model neu-det --out eval/neu2-test | tee eval/neu2-test.txt
cd "$REPO"
timeout 600 .venv/bin/python -m pytest tests/detect -q | tail -2
