#!/bin/bash
# Wear round 4: fine-tune round 3 on hard negatives. Round 3's test sets showed the false positives left come
# from sound geometry and scale (holes 20 on 10 maps, keyways 11, turning bands 10, scale 9), so this round adds
# maps where those kinds are frequent, sound and damaged, to round 3's data.
#   tools/train/train_wear4.sh            (TRAIN_DIR, default /work/lmdrepair-train; --resume continues a run)
set -e
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
NEU=${NEU_DET:-/work/shared/datasets/neu-det}
cd "$TRAIN_DIR"
export YOLO_CONFIG_DIR=$PWD/yolo-config
L="nice -n 10 $REPO/.venv/bin/lmdrepair"
T="nice -n 10 venv/bin/lmdrepair"   # the training venv (torch, ultralytics)
if [ -f runs/wear4/weights/last.pt ] && [ "$1" = "--resume" ]; then
  exec $T detect train data/wear-seg4.yaml --project runs --name wear4 --resume --threads 2 --workers 1
fi
HARD_SOUND=hole:2,keyway:1,turning_band:2,scale:1,shoulder:1
HARD_DAMAGED=hole:1,keyway:1,turning_band:1,scale:1,glare:1,stain:1
mk() { local d=$1; shift; [ -d "$d/images" ] || $L sim map-set -o "$d" --textures "$NEU" "$@" > /dev/null; }
mk data/wear-hard4-parts/sound --count 300 --seed 140000 --nuisances $HARD_SOUND --no-damage
mk data/wear-hard4-parts/damaged --count 200 --seed 150000 --nuisances $HARD_DAMAGED
# validation maps for the operating threshold (ship_wear4.sh), never trained on
mk data/wear-hard4-val/sound --count 40 --seed 230000 --nuisances $HARD_SOUND --no-damage
mk data/wear-hard4-val/damaged --count 40 --seed 240000 --nuisances $HARD_DAMAGED
if [ ! -f data/wear-hard4/data.yaml ]; then
  rm -rf data/wear-hard4-maps && mkdir -p data/wear-hard4-maps/{images,masks}
  for p in sound damaged; do
    for k in images masks; do ln -s "$PWD"/data/wear-hard4-parts/$p/$k/* data/wear-hard4-maps/$k/; done
  done
  $L detect dataset data/wear-hard4-maps -o data/wear-hard4 --tile 256 --overlap 64 --empty-fraction 0.7 \
    --split 0.92,0.08,0 --seed 0
fi
cat > data/wear-seg4.yaml <<YAML
path: $PWD/data
train: [wear-seg3/images/train, wear-hard4/images/train]
val: [wear-seg3/images/val, wear-hard4/images/val]
names:
  0: damage
YAML
exec $T detect train data/wear-seg4.yaml --project runs --name wear4 --model runs/wear3/weights/last.pt \
  --epochs 8 --imgsz 256 --batch 16 --seed 0 --workers 1 --threads 2 \
  --set time=2.0 --set flipud=0.5 --set fliplr=0.5 --set close_mosaic=1 --set optimizer=AdamW \
  --set lr0=0.0003 --set warmup_epochs=0 --set pretrained=True
