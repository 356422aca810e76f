#!/bin/bash
# Start (or with --resume, continue) the NEU-DET detector training at nice 19.
#   tools/train/train_neu.sh [--resume]     (runs in $TRAIN_DIR, default /work/lmdrepair-train)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR" || exit 1
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config LMD_TRAIN_THREADS=2
if [ "$1" = "--resume" ]; then
  exec nice -n 19 venv/bin/lmdrepair detect train data/neu-det/data.yaml --project runs --name neu-det --resume --threads 2 --workers 2
else
  exec nice -n 19 venv/bin/lmdrepair detect train data/neu-det/data.yaml --project runs --name neu-det \
    --model yolo11n.yaml --epochs 150 --imgsz 224 --batch 16 --seed 0 --workers 2 --threads 2
fi
