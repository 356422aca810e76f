#!/bin/bash
# Wear verifier round 7: its maps (seeded; the validation maps are the detector's, docs/models.md) and the
# shipped detector's boxes on them, harvested with crops wrapped round the seam (verify_harvest.py --seam-wrap).
#   tools/train/verify7_data.sh          (TRAIN_DIR, default /work/lmdrepair-train; maps already there are kept)
# then: $TRAIN_DIR/venv/bin/python tools/train/train_verifier.py verify7/train-{a,b,c,d}.npz --val verify7/val.npz \
#         --out verify7/v7.onnx --epochs 24 && ROUND=r7 tools/train/ship_verifier.sh choose verify7/v7.onnx
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
NEU=${NEU_DET:-/work/shared/datasets/neu-det}
cd "$TRAIN_DIR"
L="nice -n 5 $REPO/.venv/bin/lmdrepair"
HS=hole:2,keyway:1,turning_band:2,scale:1,shoulder:1   # train_wear4.sh's hard mixes
HD=hole:1,keyway:1,turning_band:1,scale:1,glare:1,stain:1
mk() { local d=$1; shift; [ -d "$d/images" ] || { rm -rf "$d"; $L sim map-set -o "$d" --textures "$NEU" "$@" > /dev/null; }; }
# validation: the detector's validation maps (ship_wear4.sh, ship_verifier.sh)
mk data/wear-val-maps --count 80 --seed 200000
mk data/wear-nuis-val/damaged --count 60 --seed 210000 --nuisances 6
mk data/wear-nuis-val/sound --count 40 --seed 220000 --nuisances 6 --no-damage
mk data/wear-hard4-val/sound --count 40 --seed 230000 --nuisances $HS --no-damage
mk data/wear-hard4-val/damaged --count 40 --seed 240000 --nuisances $HD
mk data/verify-val608/damaged --count 30 --seed 840000 --nuisances 6 --px-per-mm 6.08
mk data/verify-val608/sound --count 30 --seed 850000 --nuisances 6 --no-damage --px-per-mm 6.08
# training: round 5's seeds (700000-, 770000-) and 390 more maps at 6.08 px/mm (860000-)
V=data/v7
mk $V/nd-3 --count 200 --seed 700000 --nuisances 6
mk $V/nf-3 --count 150 --seed 710000 --nuisances 6 --no-damage
mk $V/hd-3 --count 80 --seed 720000 --nuisances $HD
mk $V/hs-3 --count 80 --seed 730000 --nuisances $HS --no-damage
mk $V/clean-3 --count 100 --seed 740000
mk $V/nd-608 --count 50 --seed 750000 --nuisances 6 --px-per-mm 6.08
mk $V/nf-608 --count 50 --seed 760000 --nuisances 6 --no-damage --px-per-mm 6.08
mk $V/nd-3b --count 300 --seed 770000 --nuisances 6
mk $V/nf-3b --count 200 --seed 780000 --nuisances 6 --no-damage
mk $V/hd-3b --count 120 --seed 790000 --nuisances $HD
mk $V/hs-3b --count 120 --seed 800000 --nuisances $HS --no-damage
mk $V/nd-608b --count 60 --seed 810000 --nuisances 6 --px-per-mm 6.08
mk $V/nf-608b --count 60 --seed 820000 --nuisances 6 --no-damage --px-per-mm 6.08
mk $V/hd-608 --count 80 --seed 860000 --nuisances $HD --px-per-mm 6.08
mk $V/hs-608 --count 80 --seed 865000 --nuisances $HS --no-damage --px-per-mm 6.08
mk $V/nd-608c --count 115 --seed 870000 --nuisances 6 --px-per-mm 6.08
mk $V/nf-608c --count 115 --seed 880000 --nuisances 6 --no-damage --px-per-mm 6.08
mkdir -p verify7
# two harvests at a time, one onnxruntime thread each (2 cores)
H="nice -n 5 env LMD_THREADS=1 $REPO/.venv/bin/python $REPO/tools/train/verify_harvest.py"
$H verify7/val.npz --gt-jitter 0 --seam-wrap data/wear-val-maps data/wear-nuis-val/damaged data/wear-nuis-val/sound \
   data/wear-hard4-val/damaged data/wear-hard4-val/sound &
$H verify7/val608.npz --gt-jitter 0 --seam-wrap data/verify-val608/damaged data/verify-val608/sound
wait
$H verify7/train-a.npz --seam-wrap $V/nd-3 $V/nf-3 $V/hd-3 $V/hs-3 $V/clean-3 $V/nd-3b &
$H verify7/train-b.npz --seam-wrap $V/nf-3b $V/hd-3b $V/hs-3b
$H verify7/train-d.npz --seam-wrap $V/nd-608c $V/nf-608c
wait
$H verify7/train-c.npz --seam-wrap $V/nd-608 $V/nf-608 $V/nd-608b $V/nf-608b $V/hd-608 $V/hs-608
