#!/bin/bash
# Wear round 6 (train_wear6.sh: round 4 fine-tuned on pit- and ring-rich maps), with the shipped round-5
# verifier. Two steps, VALIDATION maps only:
#   tools/train/ship_wear6.sh compare [weights.pt]  export the candidate; harvest its boxes on the validation maps
#                                                   (verify_harvest.py) and choose min_prob + threshold for it with
#                                                   the shipped verifier (verify_choose.py, the round-5 rule); build
#                                                   exports/wear-r6v/ and `detect val` it on the validation maps,
#                                                   next to round 5's results (eval/r5-*.txt)
#   tools/train/ship_wear6.sh ship                  the candidate's segmenter and card into the package, torch
#                                                   reference, tests
# The test sets are evaluated afterwards by eval_wear3.sh (ROUND=r6), once.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR"
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config
PY="$REPO/.venv/bin/python"
L="nice -n 5 $REPO/.venv/bin/lmdrepair"
M=$REPO/src/lmdrepair/models/wear
C=exports/wear-r6v
VAL3="wear-val-maps wear-nuis-val/damaged wear-nuis-val/sound wear-hard4-val/damaged wear-hard4-val/sound"
VAL608="verify-val608/damaged verify-val608/sound"
mkdir -p exports eval verify
case "${1:-}" in
compare)
  W=${2:-runs/wear6/weights/last.pt}
  cp "$W" exports/wear-r6.pt
  venv/bin/lmdrepair detect export exports/wear-r6.pt --out exports/wear-r6.onnx --sample-dir data/wear-seg3/images/val \
    --n-samples 32 --card px_per_mm=3.0 --card tile=256 --card overlap=64 --card conf=0.25
  # the candidate's own boxes on the validation maps, no jittered truth (as verify/val.npz for round 4)
  "$PY" "$REPO/tools/train/verify_harvest.py" verify/val-r6.npz --model exports/wear-r6.onnx --gt-jitter 0 \
    $(for d in $VAL3; do echo "data/$d"; done)
  "$PY" "$REPO/tools/train/verify_harvest.py" verify/val608-r6.npz --model exports/wear-r6.onnx --gt-jitter 0 \
    $(for d in $VAL608; do echo "data/$d"; done)
  "$PY" "$REPO/tools/train/verify_choose.py" "$M-verify.onnx" verify/val-r6.npz verify/val608-r6.npz \
    --instances wear-val-maps=182 nuis-val/damaged=147 hard4-val/damaged=95 val608/damaged=68 | tee eval/r6-verify-choice.txt
  rm -rf "$C" && mkdir -p "$C"
  cp exports/wear-r6.onnx "$C/wear.onnx" && cp "$M-verify.onnx" "$C/wear-verify.onnx"
  "$PY" - exports/wear-r6.json "$C/wear.json" eval/r6-verify-choice.txt "$M.json" <<'PY'
import json, sys
src, dst, choice, shipped = sys.argv[1:]
pick = json.loads(open(choice).read().splitlines()[-1])["pick"]
card = json.load(open(src))
card["conf"] = pick["conf"]
card["verifier"] = {"model": "wear-verify.onnx", "min_prob": pick["min_prob"]}
for k in ("verifier_training",):
    card[k] = json.load(open(shipped))[k]
open(dst, "w").write(json.dumps(card, indent=1) + "\n")
print("candidate: conf", pick["conf"], "min_prob", pick["min_prob"])
PY
  for d in $VAL3 $VAL608; do n=$(echo "$d" | tr / -); rm -rf "eval/r6-$n"
    $L detect val "data/$d" --model "$C/wear.onnx" --out "eval/r6-$n" > "eval/r6-$n.txt"
    echo "$d"; echo "  r5: $(tail -1 eval/r5-$n.txt 2>/dev/null || tail -1 eval/v608-verify-${n#verify-val608-}.txt)"
    echo "  r6: $(tail -1 eval/r6-$n.txt)"; done
  ;;
ship)
  cp "$C/wear.onnx" "$M.onnx"
  "$PY" - "$M.json" "$C/wear.json" <<'PY'
import json, sys
dst, cand = sys.argv[1:]
old, card = json.load(open(dst)), json.load(open(cand))
card["conf_chosen_on"] = (
    "with the round-5 second-stage verifier: conf and the verifier's min_prob chosen together on this segmenter's own "
    "boxes on the validation maps (80 clean, seeds 200000-; 60 damaged + 6 nuisances, 210000-; 40 sound + nuisances, "
    "220000-; 40 + 40 damaged / sound + hard nuisances, 240000- / 230000-; 30 + 30 damaged / sound + nuisances at "
    "6.08 px/mm, 840000- / 850000-): <= 0.1 false positives per sound map, then the most recall "
    "(tools/train/ship_wear6.sh compare, eval/r6-verify-choice.txt), confirmed with detect val on those maps")
card["training"] = {
    "round": 6, "start": "round 4 (runs/wear4 last.pt, epoch 4), fine-tuned",
    "data": "700 maps drawing pit bands and ring wear 6 times in 8 (sim map-set --kinds pits:4,ring:2,groove:1,wear:1; "
            "400 damaged + 6 nuisances, seeds 160000-; 150 damaged + hard nuisances, 170000-; 150 clean, 180000-; "
            "NEU-DET textures), 256-px tiles keeping 30 % of the empty ones, + a seeded replay sample of 4,000 of "
            "rounds 3-4's training tiles (tools/train/train_wear6.sh)",
    "previous": old.get("training")}
open(dst, "w").write(json.dumps(card, indent=1) + "\n")
PY
  nice -n 5 venv/bin/python "$REPO/tests/detect/data/make_wear_ref.py" exports/wear-r6.pt
  cd "$REPO" && timeout 900 .venv/bin/python -m pytest tests/detect tests/inspect -q | tail -2
  ;;
*) echo "usage: $0 compare [weights.pt] | ship" >&2; exit 2 ;;
esac
