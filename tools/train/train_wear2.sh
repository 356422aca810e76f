#!/bin/bash
# Round 2 of the wear segmenter: fine-tune round 1's best.pt (copied to exports/wear-round1.pt)
# for 20 min on 720 maps (round 1's 420, seeds 100000-100419, + 300 new, seeds 110000-110299)
# at a lower learning rate:
#   lmdrepair sim map-set -o wm-a --count 420 --seed 100000; lmdrepair sim map-set -o wm-b --count 300 --seed 110000
#   (merged into data/wear-maps2)  lmdrepair detect dataset data/wear-maps2 -o data/wear-seg2 \
#       --split 0.92,0.08,0 --seed 0 --tile 256 --overlap 64 --empty-fraction 0.2
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR" || exit 1
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config LMD_TRAIN_THREADS=2
exec nice -n 19 venv/bin/lmdrepair detect train data/wear-seg2/data.yaml --project runs --name wear2 \
  --model exports/wear-round1.pt --epochs 8 --imgsz 256 --batch 16 --seed 0 --workers 2 --threads 2 \
  --set time=0.33 --set flipud=0.5 --set fliplr=0.5 --set close_mosaic=2 --set optimizer=AdamW \
  --set lr0=0.0005 --set warmup_epochs=0 --set pretrained=True
