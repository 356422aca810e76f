#!/bin/bash
# Start (or with --resume, continue) the wear segmenter training at nice 19.
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR" || exit 1
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config LMD_TRAIN_THREADS=2
if [ "$1" = "--resume" ]; then
  exec nice -n 19 venv/bin/lmdrepair detect train data/wear-seg/data.yaml --project runs --name wear --resume --threads 2 --workers 2
else
  exec nice -n 19 venv/bin/lmdrepair detect train data/wear-seg/data.yaml --project runs --name wear \
    --model yolo11n-seg.yaml --epochs 40 --imgsz 256 --batch 16 --seed 0 --workers 2 --threads 2 \
    --set time=1.35 --set flipud=0.5 --set fliplr=0.5 --set close_mosaic=4
fi
