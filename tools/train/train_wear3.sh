#!/bin/bash
# Wear round 3: fine-tune the shipped wear model (rebuilt from its ONNX) on clean + nuisance maps.
set -e
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR"
export YOLO_CONFIG_DIR=$PWD/yolo-config
L="nice -n 10 venv/bin/lmdrepair"
# the starting weights: the model shipped before this round, rebuilt from its ONNX (the ONNX is in git, the .pt is not)
[ -f exports/wear-rebuilt.pt ] || { mkdir -p exports; venv/bin/python "$REPO/tools/train/onnx_to_pt.py" \
  "$REPO/src/lmdrepair/models/wear.onnx" yolo11n-seg.yaml 1 data/wear-seg3/images/train exports/wear-rebuilt.pt --imgsz 256; }
if [ -f runs/wear3/weights/last.pt ] && [ "$1" = "--resume" ]; then
  exec $L detect train data/wear-seg3/data.yaml --project runs --name wear3 --resume --threads 1 --workers 1
fi
exec $L detect train data/wear-seg3/data.yaml --project runs --name wear3 --model exports/wear-rebuilt.pt \
  --epochs 8 --imgsz 256 --batch 16 --seed 0 --workers 1 --threads 1 \
  --set time=2.0 --set flipud=0.5 --set fliplr=0.5 --set close_mosaic=2 --set optimizer=AdamW \
  --set lr0=0.0005 --set warmup_epochs=0 --set pretrained=True
