#!/bin/bash
# The wear verifier (second stage, lmdrepair.detect.verify): choice and shipping, on VALIDATION maps only.
#   tools/train/ship_verifier.sh choose VERIFIER.onnx   min_prob + detector threshold on the validation crops
#                                                       (verify_choose.py), then a candidate model folder
#                                                       exports/wear-verified/ and `detect val` of it on the
#                                                       validation maps, to confirm the choice on whole maps
#   tools/train/ship_verifier.sh ship                   the candidate's verifier and card into the package, tests
# ROUND=r7 (default r5): the verifier round, its harvest folder (r5: verify/, r7: verify7/) and eval/ prefix; r7's
# crops wrap round the seam of full-turn maps (verify_harvest.py --seam-wrap), so its card entry says seam_wrap.
# Data: tools/train/verify_harvest.py on fresh maps (seeds 700000-, 770000-; never seen by the detector),
# training: tools/train/train_verifier.py. The test sets are run afterwards by eval_wear3.sh (ROUND=r5), once.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR"
PY="$REPO/.venv/bin/python"
L="nice -n 5 $REPO/.venv/bin/lmdrepair"
M=$REPO/src/lmdrepair/models/wear
C=exports/wear-verified
ROUND=${ROUND:-r5}
case "$ROUND" in r5) HV=verify; WRAP=False ;; r7) HV=verify7; WRAP=True ;; *) echo "ROUND: r5 or r7" >&2; exit 2 ;; esac
VAL="wear-val-maps wear-nuis-val/damaged wear-nuis-val/sound wear-hard4-val/damaged wear-hard4-val/sound
     verify-val608/damaged verify-val608/sound"   # the last two at 6.08 px/mm (seeds 840000-, 850000-), since round 5
case "${1:-}" in
choose)
  V=${2:?verifier onnx}
  "$PY" "$REPO/tools/train/verify_choose.py" "$V" $HV/val.npz $HV/val608.npz \
    --instances wear-val-maps=182 nuis-val/damaged=147 hard4-val/damaged=95 val608/damaged=68 \
    | tee eval/verify-choice-$ROUND.txt
  rm -rf "$C" && mkdir -p "$C"
  cp "$M.onnx" "$C/wear.onnx" && cp "$V" "$C/wear-verify.onnx" && cp "$V.json" "$C/wear-verify.json"
  "$PY" - "$M.json" "$C/wear.json" eval/verify-choice-$ROUND.txt $WRAP <<'PY'
import json, sys
src, dst, choice, wrap = sys.argv[1:]
pick = json.loads(open(choice).read().splitlines()[-1])["pick"]
card = json.load(open(src))
card["conf"] = pick["conf"]
card["verifier"] = {"model": "wear-verify.onnx", "min_prob": pick["min_prob"]}
if wrap == "True":
    card["verifier"]["seam_wrap"] = True
open(dst, "w").write(json.dumps(card, indent=1) + "\n")
print("candidate: conf", pick["conf"], "min_prob", pick["min_prob"])
PY
  for d in $VAL; do n=$(echo "$d" | tr / -); rm -rf "eval/$ROUND-$n"
    $L detect val "data/$d" --model "$C/wear.onnx" --out "eval/$ROUND-$n" > "eval/$ROUND-$n.txt"; tail -1 "eval/$ROUND-$n.txt"; done
  ;;
ship)
  cp "$C/wear-verify.onnx" "$M-verify.onnx"
  "$PY" - "$M.json" "$C/wear.json" "$C/wear-verify.json" "$ROUND" <<'PY'
import json, sys
dst, cand, rec, rnd = sys.argv[1:]
card, new, tr = json.load(open(dst)), json.load(open(cand)), json.load(open(rec))
card["conf"] = new["conf"]
card["verifier"] = new["verifier"]
data = ("the detector's own merged, refined boxes (thresholds 0.1 and 0.25) on fresh maps never used to train it "
        "(tools/train/verify_harvest.py): seeds 700000- (200 damaged + 6 nuisances, 150 sound + nuisances, 80 + 80 "
        "hard damaged / sound, 100 clean, 50 + 50 at 6.08 px/mm) and 770000- (300 damaged, 200 sound, 120 + 120 hard, "
        "60 + 60 at 6.08 px/mm)")
if rnd == "r7":
    data += (" and 860000- (80 + 80 hard damaged / sound and 115 + 115 damaged / sound with 6 nuisances, all at "
             "6.08 px/mm), crops of full-turn maps wrapped round the seam (--seam-wrap)")
cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "CPU")
card["verifier_training"] = {
    "round": rnd,
    "data": data + "; a box matching a true defect at IoU >= 0.5 is damage, one overlapping none is "
            "not, others are left out; plus two jittered crops of every true box",
    "train_crops": tr["train_crops"], "train_damage": tr["train_damage"], "epochs": tr["epochs"],
    "wall_time_min": tr["wall_time_min"], "machine": f"shared 2-core x86-64 VM ({cpu}, no GPU), "
    f"torch {tr['torch']}, {tr['threads']} threads",
    "chosen_on": "validation crops of the detector's validation maps (tools/train/verify_choose.py: <= 0.1 false "
                 "positives per sound map, then the most recall), confirmed with detect val on those maps",
    "test_sets_evaluated": f"once (tools/train/eval_wear3.sh with ROUND={rnd}), after min_prob and conf were fixed"}
open(dst, "w").write(json.dumps(card, indent=1) + "\n")
PY
  cd "$REPO" && timeout 900 .venv/bin/python -m pytest tests/detect tests/inspect -q | tail -2
  ;;
*) echo "usage: $0 choose VERIFIER.onnx | ship" >&2; exit 2 ;;
esac
