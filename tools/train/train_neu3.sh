#!/bin/bash
# NEU-DET round 3: round 1's recipe from scratch (YOLO11n from the YAML, 224 px, seed 0) with the two changes the
# issue measured or estimated: defects have no up/down (flipud 0.5; round 1 left it at 0, so vertical-flip TTA
# hurt) and a schedule twice as long (round 1's validation mAP still rose at epoch 147 of 150). About 4.4–7 h on this
# VM's 2 cores (53–87 s an epoch): it runs across sessions (--resume continues runs/neu3/weights/last.pt, saved every epoch).
#   tools/train/train_neu3.sh [--resume]     (runs in $TRAIN_DIR, default /work/lmdrepair-train)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR" || exit 1
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config LMD_TRAIN_THREADS=2
if [ "$1" = "--resume" ]; then
  exec nice -n 19 venv/bin/lmdrepair detect train data/neu-det/data.yaml --project runs --name neu3 --resume --threads 2 --workers 2
else
  exec nice -n 19 venv/bin/lmdrepair detect train data/neu-det/data.yaml --project runs --name neu3 \
    --model yolo11n.yaml --epochs 300 --imgsz 224 --batch 16 --seed 0 --workers 2 --threads 2 --set flipud=0.5
fi
