#!/bin/bash
# The wear model's TEST sets, evaluated once after ship_wear3.sh (nothing here feeds back into a choice):
# fresh clean maps (3 and 6.08 px/mm), nuisance maps with and without damage (3 and 6.08 px/mm),
# false positives per nuisance kind, and maps stitched from rendered video (bench/inspect_bench.py --wear-set).
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
TRAIN_DIR=${TRAIN_DIR:-/work/lmdrepair-train}
NEU=${NEU_DET:-/work/shared/datasets/neu-det}
cd "$TRAIN_DIR"
L="$REPO/.venv/bin/lmdrepair"
mk() { local d=$1; shift; [ -d "$d/images" ] || $L sim map-set -o "$d" "$@" > /dev/null; }
mkdir -p data/test eval/${ROUND:-r3}-test
mk data/test/fresh-3 --count 150 --seed 300000
mk data/test/fresh-608 --count 60 --seed 400000 --px-per-mm 6.08
mk data/test/nf-3 --count 20 --seed 500000 --nuisances 6 --no-damage --textures "$NEU"
mk data/test/nd-3 --count 20 --seed 510000 --nuisances 6 --textures "$NEU"
mk data/test/nf-608 --count 20 --seed 600000 --nuisances 6 --no-damage --textures "$NEU" --px-per-mm 6.08
mk data/test/nd-608 --count 20 --seed 610000 --nuisances 6 --textures "$NEU" --px-per-mm 6.08
for s in fresh-3 fresh-608 nf-3 nd-3 nf-608 nd-608; do
  rm -rf eval/${ROUND:-r3}-test/$s && $L detect val data/test/$s --model wear --out eval/${ROUND:-r3}-test/$s > eval/${ROUND:-r3}-test/$s.txt
done
if [ "${PER_KIND:-1}" = 1 ]; then
  i=0
  for k in stain oil fingerprint oxidation scale fretting scratch glare blur exposure seam turning_band keyway hole shoulder; do
    mk data/test/kind-$k --count 10 --seed $((520000 + 1000 * i)) --nuisances $k:2 --no-damage --textures "$NEU"
    rm -rf eval/${ROUND:-r3}-test/kind-$k && $L detect val data/test/kind-$k --model wear --out eval/${ROUND:-r3}-test/kind-$k > /dev/null
    i=$((i + 1))
  done
fi
cd "$REPO"
.venv/bin/python - "$TRAIN_DIR/eval/${ROUND:-r3}-test" <<'PY'
import json, sys
from pathlib import Path
ev = Path(sys.argv[1])
out = {}
for p in sorted(ev.glob("*/metrics.json")):
    m = json.loads(p.read_text())
    conf = m["conf"]
    row = min(m["threshold_sweep"], key=lambda r: abs(r["conf"] - conf))
    out[p.parent.name] = {"maps": m["images"], "instances": m["instances"], "conf": conf,
                          "fp": row["false_positives"], "fp_per_map": row["false_positives"] / m["images"],
                          "map50": m.get("map50"), "map50_95": m.get("map50_95"), "precision": m.get("precision"),
                          "recall": m.get("recall"),
                          "per_kind_recall": {k: v["recall"] for k, v in m.get("per_kind_recall", {}).items()}}
(ev / "summary.json").write_text(json.dumps(out, indent=1) + "\n")
for k, v in out.items():
    print(k, json.dumps(v))
PY
