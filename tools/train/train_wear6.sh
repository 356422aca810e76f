#!/bin/bash
# Wear round 6: fine-tune round 4 on maps rich in pit bands and ring wear. With the round-5 verifier the
# false positives met their floor; what keeps recall under 95 % on the validation maps is the segmenter
# scoring sparse, shallow pit bands (and some rings) at 0.01-0.3 (tools/train/README.md, "round 6"). The new
# maps draw pits and rings 6 times in 8 (`sim map-set --kinds`); a replay sample of rounds 3-4's tiles keeps
# what those rounds learnt, at about half the tiles per epoch of round 4.
#   tools/train/train_wear6.sh            (TRAIN_DIR, default /work/lmdrepair-train; --resume continues a run)
set -e
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
NEU=${NEU_DET:-/work/shared/datasets/neu-det}
REPLAY=${REPLAY:-4000}
cd "$TRAIN_DIR"
export YOLO_CONFIG_DIR=$PWD/yolo-config
L="nice -n 10 $REPO/.venv/bin/lmdrepair"
T="nice -n 10 venv/bin/lmdrepair"   # the training venv (torch, ultralytics)
if [ -f runs/wear6/weights/last.pt ] && [ "$1" = "--resume" ]; then
  exec $T detect train data/wear-seg6.yaml --project runs --name wear6 --resume --threads 2 --workers 1
fi
KINDS=pits:4,ring:2,groove:1,wear:1
HARD_DAMAGED=hole:1,keyway:1,turning_band:1,scale:1,glare:1,stain:1
mk() { local d=$1; shift; [ -d "$d/images" ] || $L sim map-set -o "$d" "$@" > /dev/null; }
mk data/wear-pits6-parts/nd --count 400 --seed 160000 --nuisances 6 --kinds $KINDS --textures "$NEU"
mk data/wear-pits6-parts/hd --count 150 --seed 170000 --nuisances $HARD_DAMAGED --kinds $KINDS --textures "$NEU"
mk data/wear-pits6-parts/clean --count 150 --seed 180000 --kinds $KINDS
if [ ! -f data/wear-pits6/data.yaml ]; then
  rm -rf data/wear-pits6-maps && mkdir -p data/wear-pits6-maps/{images,masks}
  for p in nd hd clean; do
    for k in images masks; do ln -s "$PWD"/data/wear-pits6-parts/$p/$k/* data/wear-pits6-maps/$k/; done
  done
  $L detect dataset data/wear-pits6-maps -o data/wear-pits6 --tile 256 --overlap 64 --empty-fraction 0.3 \
    --split 0.92,0.08,0 --seed 0
fi
# replay: a fixed, seeded sample of rounds 3-4's training tiles (their labels sit beside them under labels/)
if [ ! -f data/wear-seg6-replay.txt ]; then
  "$REPO/.venv/bin/python" - "$REPLAY" > data/wear-seg6-replay.txt.tmp <<'PY'
import sys
from pathlib import Path
import numpy as np
tiles = sorted(p for d in ("wear-seg3", "wear-hard4") for p in Path("data", d, "images", "train").resolve().glob("*.png"))
pick = np.random.default_rng(6).choice(len(tiles), size=min(int(sys.argv[1]), len(tiles)), replace=False)
print("\n".join(str(tiles[i]) for i in sorted(pick)))
PY
  mv data/wear-seg6-replay.txt.tmp data/wear-seg6-replay.txt
fi
cat > data/wear-seg6.yaml <<YAML
path: $PWD/data
train: [wear-pits6/images/train, $PWD/data/wear-seg6-replay.txt]
val: [wear-seg3/images/val, wear-hard4/images/val, wear-pits6/images/val]
names:
  0: damage
YAML
exec $T detect train data/wear-seg6.yaml --project runs --name wear6 --model runs/wear4/weights/last.pt \
  --epochs 5 --imgsz 256 --batch 16 --seed 0 --workers 1 --threads 2 \
  --set time=${HOURS:-1.25} --set flipud=0.5 --set fliplr=0.5 --set close_mosaic=1 --set optimizer=AdamW \
  --set lr0=0.0003 --set warmup_epochs=0 --set pretrained=True
