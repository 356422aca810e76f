#!/bin/bash
# Wear round 4 (train_wear4.sh: round 3 fine-tuned on hard negatives). Two steps, VALIDATION maps only:
#   tools/train/ship_wear4.sh compare [weights.pt]   export the candidate beside the weights, validate it and the
#                                                    shipped model on the same maps, choose each one's threshold
#   tools/train/ship_wear4.sh choose                 the threshold choice again on those results
#   tools/train/ship_wear4.sh ship                   copy the candidate in with its threshold, torch reference, tests
# The test sets are evaluated afterwards by eval_wear3.sh (ROUND=r4), once.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
cd "$TRAIN_DIR"
export YOLO_CONFIG_DIR=$TRAIN_DIR/yolo-config
M=$REPO/src/lmdrepair/models/wear.onnx
L="nice -n 5 $REPO/.venv/bin/lmdrepair"
# kind:folder — the clean and damaged maps give recall / F1, the sound ones false positives per map
VAL="clean:wear-val-maps damaged:wear-nuis-val/damaged sound:wear-nuis-val/sound damaged:wear-hard4-val/damaged sound:wear-hard4-val/sound"
choose() {  # $1 = model tag (eval/<tag>-<set>/metrics.json) → eval/<tag>-threshold.json
  "$REPO/.venv/bin/python" - "$1" $VAL <<'PY'
import json, sys
from pathlib import Path
tag, sets = sys.argv[1], [a.split(":", 1) for a in sys.argv[2:]]
ms = [(kind, json.loads(Path(f"eval/{tag}-{d.replace('/', '-')}/metrics.json").read_text())) for kind, d in sets]
grid = [r["conf"] for r in ms[0][1]["threshold_sweep"]]
n_sound = sum(m["images"] for k, m in ms if k == "sound")
rows = []
for i, conf in enumerate(grid):
    rs = [(k, m["threshold_sweep"][i]) for k, m in ms]
    assert all(r["conf"] == conf for _, r in rs)
    n_gt = sum(m["instances"] for k, m in ms if k != "sound")
    found = n_gt - sum(r["missed"] for k, r in rs if k != "sound")
    fp = sum(r["false_positives"] for k, r in rs if k != "sound")
    prec, rec = found / max(found + fp, 1), found / n_gt
    rows.append({"conf": conf, "recall": rec, "f1": 2 * prec * rec / max(prec + rec, 1e-12),
                 "sound_fp_per_map": sum(r["false_positives"] for k, r in rs if k == "sound") / n_sound})
# as round 3: <= 0.1 false positives per sound map and recall >= 0.95, best F1 among those;
# else the lowest sound FP rate with recall >= 0.95; and where no threshold reaches 0.95 (the hard
# damaged maps hold defects half hidden by sound geometry), as `detect val` chooses
# (mapval.choose_threshold): best F1 among thresholds within 0.005 of the best recall
ok = [r for r in rows if r["sound_fp_per_map"] <= 0.1 and r["recall"] >= 0.95]
reach = [r for r in rows if r["recall"] >= 0.95]
if ok:
    pick = max(ok, key=lambda r: (r["f1"], r["conf"]))
elif reach:
    pick = min(reach, key=lambda r: (r["sound_fp_per_map"], -r["f1"]))
else:
    bar = max(r["recall"] for r in rows) - 0.005
    pick = max([r for r in rows if r["recall"] >= bar - 1e-12], key=lambda r: (r["f1"], r["conf"]))
summary = {"pick": pick, "map50": {f"{k}:{d}": m["map50"] for (k, d), (_, m) in zip(sets, ms)}, "sweep": rows}
Path(f"eval/{tag}-threshold.json").write_text(json.dumps(summary, indent=1) + "\n")
print(tag, "operating threshold", json.dumps(pick), "box mAP@0.5", json.dumps(summary["map50"]))
PY
}
validate() {  # $1 = tag, $2 = model
  for kd in $VAL; do d=${kd#*:}; n=$(echo "$d" | tr / -); rm -rf "eval/$1-$n"
    $L detect val "data/$d" --model "$2" --out "eval/$1-$n" > "eval/$1-$n.txt"; done
  choose "$1"
}
mkdir -p exports eval
case "${1:-}" in
compare)
  W=${2:-runs/wear4/weights/best.pt}
  cp "$W" exports/wear-r4.pt
  # exported beside the weights (the export reads its own card back: it may not overwrite the shipped one)
  venv/bin/lmdrepair detect export exports/wear-r4.pt --out exports/wear-r4.onnx --sample-dir data/wear-seg3/images/val \
    --n-samples 32 --card px_per_mm=3.0 --card tile=256 --card overlap=64 --card conf=0.25
  validate r4 exports/wear-r4.onnx
  validate r3v "$M"   # the shipped model (round 3) on the same maps, refined boxes as localize now runs
  ;;
choose)  # the threshold choice again, on the validation results already there
  choose r4; choose r3v ;;
ship)
  conf=$("$REPO/.venv/bin/python" -c "import json; print(json.load(open('eval/r4-threshold.json'))['pick']['conf'])")
  cp exports/wear-r4.onnx "$M"
  "$REPO/.venv/bin/python" - "${M%.onnx}.json" exports/wear-r4.json "$conf" <<'PY'
import json, sys
dst, src, conf = sys.argv[1], sys.argv[2], float(sys.argv[3])
card = json.load(open(src))
card["conf"] = conf
card["conf_chosen_on"] = ("validation maps: 80 clean (seeds 200000-), 60 damaged + 6 nuisances (210000-), 40 sound + "
                          "nuisances (220000-), 40 damaged + hard nuisances (240000-), 40 sound + hard nuisances "
                          "(230000-), 3 px/mm: best F1 on the damaged maps among thresholds with <= 0.1 false "
                          "positives per sound map and recall >= 0.95, else the lowest false-positive rate with "
                          "recall >= 0.95, else (no threshold reaches 0.95 on these maps) the best F1 within 0.005 of "
                          f"the best recall (chosen {conf}; eval/r4-threshold.json)")
open(dst, "w").write(json.dumps(card, indent=1) + "\n")
PY
  nice -n 5 venv/bin/python "$REPO/tests/detect/data/make_wear_ref.py" exports/wear-r4.pt
  cd "$REPO" && timeout 900 .venv/bin/python -m pytest tests/detect tests/inspect -q | tail -2
  ;;
*) echo "usage: $0 compare [weights.pt] | ship" >&2; exit 2 ;;
esac
