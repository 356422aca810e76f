"""Write /work/main/docs/models.md from the shipped model's metadata, the run record and the evaluations.

    /work/main/.venv/bin/python write_card.py    (after ./ship.sh)
"""

import csv
import json
import os
from pathlib import Path

T = Path(os.environ.get("TRAIN_DIR", "/work/lmdrepair-train"))   # runs, data, evaluations (outside the repo)
MAIN = Path(__file__).resolve().parents[2]
meta = json.loads((MAIN / "src/lmdrepair/models/neu-det.json").read_text())
run = json.loads((T / "runs/neu-det/lmdrepair_run.json").read_text())
test = json.loads((T / "eval/neu-det-test/metrics.json").read_text())
val = json.loads((T / "eval/neu-det-val/metrics.json").read_text())
rows = list(csv.DictReader((T / "runs/neu-det/results.csv").open()))
bench = [json.loads(l) for l in (T / "eval/bench.jsonl").read_text().splitlines() if l.strip()]
ep = meta["checkpoint"]["epoch"] + 1  # ultralytics stores the 0-based index of the last finished epoch
if ep <= 0:  # a finished run's stripped best.pt says -1: take the row of best fitness (0.1 mAP50 + 0.9 mAP50-95)
    key50 = next(k for k in rows[0] if "mAP50(B)" in k)
    key95 = next(k for k in rows[0] if "mAP50-95(B)" in k)
    ep = int(max(rows, key=lambda r: 0.1 * float(r[key50]) + 0.9 * float(r[key95]))["epoch"])
row = next(r for r in rows if int(r["epoch"]) == ep)
last = rows[-1]
# results.csv "time" is cumulative within one training session and restarts at a resume
times = [float(r["time"]) for r in rows]
hours = (sum(a for a, b in zip(times, times[1:]) if b < a) + times[-1]) / 3600
THESIS = {"crazing": (54.5, 19.0), "inclusion": (81.9, 40.8), "patches": (92.4, 54.2),
          "pitted_surface": (79.7, 39.8), "rolled-in_scale": (55.1, 18.5), "scratches": (80.5, 40.2)}


def pct(v):
    return "–" if v != v else f"{100 * v:.1f}"


per_class = ["| class | test images | instances | P % | R % | AP@0.5 % | AP@0.5:0.95 % | thesis AP@0.5 % | thesis AP@0.5:0.95 % |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
for name, c in test["per_class"].items():
    t50, t5095 = THESIS[name]
    per_class.append(f"| {name} | {c['images']} | {c['instances']} | {pct(c['precision'])} | {pct(c['recall'])} | "
                     f"{pct(c['ap50'])} | {pct(c['ap50_95'])} | {t50} | {t5095} |")
per_class.append(f"| **all** | {test['images']} | {test['instances']} | {pct(test['precision'])} | {pct(test['recall'])} | "
                 f"**{pct(test['map50'])}** | **{pct(test['map50_95'])}** | 73.9 | 37.1 |")
floor_ok = test["map50"] >= 0.70
bench_rows = "\n".join(
    f"| {b['tile']} px → {224} ({b['scale']}×) | {b['tiles']} | {b['median_s']:.2f} s | {', '.join(map(str, b['loadavg']))} |"
    for b in bench)

def wear_section() -> str:
    """Section 2 of the card, from the shipped wear model and its evaluations (empty note if not shipped)."""
    wmeta_path = MAIN / "src/lmdrepair/models/wear.json"
    if not wmeta_path.is_file():
        return "## 2. Wear segmenter for stitched maps — not shipped yet\n"
    wmeta = json.loads(wmeta_path.read_text())
    def run_of(name):
        rec = json.loads((T / f"runs/{name}/lmdrepair_run.json").read_text())
        rows_ = list(csv.DictReader((T / f"runs/{name}/results.csv").open()))
        times_ = [float(r["time"]) for r in rows_]
        hours_ = (sum(a for a, b in zip(times_, times_[1:]) if b < a) + times_[-1]) / 3600
        last_ = rows_[-1]
        return rec, rows_, hours_, 100 * float(last_["metrics/mAP50(B)"])

    wrun, wrows, whours, w_map = run_of("wear")
    w2run, w2rows, w2hours, w2_map = run_of("wear2")
    evals = {k: json.loads((T / f"eval/{k}/metrics.json").read_text())
             for k in ("wear-val", "wear-test-maps", "wear-test-maps-608") if (T / f"eval/{k}/metrics.json").is_file()}
    wbench = [json.loads(l) for l in (T / "eval/bench-wear.jsonl").read_text().splitlines() if l.strip()] \
        if (T / "eval/bench-wear.jsonl").is_file() else []
    label = {"wear-val": "validation maps (threshold chosen here), seeds 200000–200079, 3 px/mm",
             "wear-test-maps": "**fresh test maps**, seeds 300000–300149, 3 px/mm",
             "wear-test-maps-608": "**fresh test maps**, seeds 400000–400059, 6.08 px/mm (thesis scale, resampled)"}
    rows = ["| map set | maps | instances | box mAP@0.5 % | mAP@0.5:0.95 % | P % | R % | wear | groove | ring | pits | mask IoU % |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for k, m in evals.items():
        kr = m["per_kind_recall"]
        kinds = " | ".join(pct(kr[x]["recall"]) if x in kr else "–" for x in ("wear", "groove", "ring", "pits"))
        rows.append(f"| {label[k]} | {m['images']} | {m['instances']} | {pct(m['map50'])} | {pct(m['map50_95'])} | "
                    f"{pct(m['precision'])} | {pct(m['recall'])} | {kinds} | {pct(m['mask_iou_mean'])} |")
    test = evals.get("wear-test-maps", {})
    ok = test and test["map50"] >= 0.90 and test["recall"] >= 0.95
    brows = "\n".join(f"| {b['map_px'][0]}×{b['map_px'][1]} at {b['map_px_per_mm']} px/mm → {b['model_px_per_mm']} px/mm | "
                      f"{b['tiles']} | {b['median_s']:.2f} s | {', '.join(map(str, b['loadavg']))} |" for b in wbench)
    targs = wrun["args"]
    extra = {k: targs[k] for k in ("time", "flipud", "fliplr", "close_mosaic") if k in targs}
    return f"""## 2. `wear` — damage segmenter for stitched surface maps (default of `inspect localize` and the demo)

| | |
|---|---|
| architecture | YOLO11n-seg (`yolo11n-seg.yaml`), built from the YAML, **no pretrained weights** |
| class | `damage` (one class: wear cavities, grooves, ring wear, pit bands) |
| operating point (`wear.json`) | maps resampled to **{wmeta['px_per_mm']} px/mm**, {wmeta['tile']}-px tiles with {wmeta['overlap']}-px overlap, merged across tiles and across the 0°/360° seam; score threshold **{wmeta['conf']}** ({wmeta.get('conf_chosen_on', '')}) |
| data | `lmdrepair sim map-set --count 420 --seed 100000 --px-per-mm 3.0`: 420 random parts (radius 20–80 mm, length 60–220 mm, 1–4 non-overlapping defects of random kind, size, depth and profile), each rendered with its own texture, defect look, light direction, gain and noise, grey or colour; a pit band's label is the convex hull of its pits |
| tiles | `lmdrepair detect dataset <maps> --tile 256 --overlap 64 --empty-fraction 0.2 --split 0.92,0.08,0`: train {wrun['split']['counts']['train']}, val {wrun['split']['counts']['val']} tiles, split by map |
| training, round 1 | from scratch: {len(wrows)} epochs in {whours:.2f} h on the 2-core VM (imgsz 256, batch 16, {', '.join(f'{k}={v}' for k, v in extra.items())}); tile val mAP@0.5 {w_map:.1f} % |
| training, round 2 (shipped) | fine-tune of round 1's `best.pt` on 720 maps (round 1's + 300 new, seeds 110000–110299; {w2run['split']['counts']['train']} train / {w2run['split']['counts']['val']} val tiles), AdamW lr0 0.0005, no warm-up: {len(w2rows)} epochs in {w2hours:.2f} h; tile val mAP@0.5 {w2_map:.1f} %; shipped `best.pt` |
| ONNX export check | {len(wmeta['export_check']['images'])} val tiles: max box difference {wmeta['export_check']['max_box_px']:.4f} px, max score difference {wmeta['export_check']['max_score']:.5f}, unmatched {wmeta['export_check']['unmatched']} → {'passed' if wmeta['export_check']['passed'] else 'FAILED'} |

### Metrics on whole maps (`lmdrepair detect val <map set> --model wear`, ONNX, no torch)

Each map is run whole, the way `localize` runs it; a true defect counts as found when one predicted box
overlaps its box with IoU ≥ 0.5 (matched one-to-one by score for P, R and AP; the recall per kind counts
any such box); mask IoU of the found instances (predicted polygon against the true mask).

{chr(10).join(rows)}

**Floor (fresh seeded maps: ≥ 90 % box mAP@0.5, ≥ 95 % recall at the operating threshold): {'reached' if ok else 'NOT reached'}.**
Reproduce: `lmdrepair sim map-set -o maps --count 150 --seed 300000 && lmdrepair detect val maps --model wear --out eval`
(`per_kind.md` there also has precision/recall at every threshold from 0.1 to 0.9).

### Speed (`bench/detect_bench.py --wear`: the localize path on a thesis-size map)

| map | tiles | median time | load average |
|---|---:|---:|---:|
{brows}

### Commands

```bash
lmdrepair sim map-set -o /work/lmdrepair-train/data/wear-maps --count 420 --seed 100000 --px-per-mm 3.0
lmdrepair detect dataset /work/lmdrepair-train/data/wear-maps -o /work/lmdrepair-train/data/wear-seg \\
    --split 0.92,0.08,0 --seed 0 --tile 256 --overlap 64 --empty-fraction 0.2
tools/train/train_wear.sh            # round 1: yolo11n-seg from its YAML, imgsz 256, --set time=1.35 flipud=0.5 close_mosaic=4
tools/train/train_wear2.sh           # round 2: fine-tune on 720 maps (data commands in the script's header)
tools/train/ship_wear.sh             # export + check, threshold on validation maps, test reference, fresh-map evaluations, bench
```
"""


card = f"""# Shipped models

Models live in `src/lmdrepair/models/` (package data) and are run with onnxruntime only;
`--model NAME` resolves `NAME.onnx` + `NAME.json` there (`lmdrepair detect models` lists them).
Training and export need the `train` extra (torch CPU build, ultralytics); nothing else does.

## 1. `neu-det` — NEU-DET 6-class steel-surface defect detector

| | |
|---|---|
| architecture | YOLO11n (`yolo11n.yaml`, 2.6 M parameters), built from the YAML, **no pretrained weights** (from scratch) |
| input | {meta['imgsz']}×{meta['imgsz']} letterboxed RGB (grey NEU images are read as 3 equal channels) |
| classes | {', '.join(meta['names'])} |
| data | `../shared/datasets/neu-det`: the 1,620 labelled images we have (the project's independent test split is kept elsewhere) |
| split | `lmdrepair detect dataset` seeded (seed {run['split']['seed']}), stratified by class, 70/20/10: train {run['split']['counts']['train']}, val {run['split']['counts']['val']}, test {run['split']['counts']['test']} images |
| shipped checkpoint | `best.pt` (best val fitness) at epoch **{ep}** of a planned {meta['checkpoint']['train_args']['epochs']} |
| training | {len(rows)} epochs in {hours:.1f} h wall time on a shared 2-core x86-64 VM (Xeon, no GPU), torch {run['environment']['torch']}, ultralytics {run['environment']['ultralytics']}, 2 torch threads, `nice 19` |
| ONNX export check | {len(meta['export_check']['images'])} test images, ONNX vs torch: max box difference {meta['export_check']['max_box_px']:.4f} px, max score difference {meta['export_check']['max_score']:.5f}, unmatched {meta['export_check']['unmatched']} → {'passed' if meta['export_check']['passed'] else 'FAILED'} (limit 1 px / 0.01) |

### Metrics (ONNX model, `lmdrepair detect val`, no torch)

Held-out test split (161 images, never used for training or model selection), next to thesis
Table 2.5 (YOLOv7 base, COCO-pretrained, RTX 3090) and Table 2.4 (YOLOv7-tiny/base: 73.9 % mAP@0.5):

{chr(10).join(per_class)}

Validation split ({val['images']} images, used for model selection): mAP@0.5 {pct(val['map50'])} %, mAP@0.5:0.95 {pct(val['map50_95'])} %.
ultralytics' own validator on the same split and epoch (results.csv): mAP@0.5 {100 * float(row['metrics/mAP50(B)']):.1f} %,
mAP@0.5:0.95 {100 * float(row['metrics/mAP50-95(B)']):.1f} %. The small difference is expected from the two AP definitions (not traced further): ours is pycocotools'
(greedy matching by score, precision envelope averaged over 101 recall points; see `lmdrepair/detect/metrics.py`),
ultralytics integrates its envelope with the trapezoid rule after prepending precision 1 at recall 0 and matches by IoU.

**Floor (≥ 70 % mAP@0.5 on our test split): {'reached' if floor_ok else 'NOT reached yet'}.**
{'' if floor_ok else f'''Training from scratch on 2 shared CPU cores is slow: an epoch took ≈35 s when the cores were free and up to
7 min while other test suites ran on them. The run continues in the background
and resumes across sessions; latest epoch in results.csv: {last['epoch'].strip()} (ultralytics val mAP@0.5
{100 * float(last['metrics/mAP50(B)']):.1f} %). Re-ship with `./ship.sh` when it is better (see below).'''}

Precision/recall are at the operating threshold conf 0.25 (IoU 0.5); APs use all predictions down to 0.001.
Figures: `confusion_matrix.png`, `pr_curve.png` next to `metrics.json` in the `--out` folder.

### Commands

```bash
# data (YOLO layout, copies images)
lmdrepair detect dataset ../shared/datasets/neu-det --out /work/lmdrepair-train/data/neu-det --split 0.7,0.2,0.1 --seed 0
# training (train venv with the `train` extra; offline; resumable)
YOLO_CONFIG_DIR=/work/lmdrepair-train/yolo-config nice -n 19 lmdrepair detect train /work/lmdrepair-train/data/neu-det/data.yaml \\
    --project /work/lmdrepair-train/runs --name neu-det --model yolo11n.yaml --epochs 150 --imgsz 224 --batch 16 --seed 0 --workers 2 --threads 2
#   continue after an interruption:  (cd /work/lmdrepair-train && setsid nohup ./train_neu.sh --resume >> logs/neu-det.log 2>&1 &)
# export + check against torch, then ship
lmdrepair detect export /work/lmdrepair-train/runs/neu-det/weights/best.pt --out src/lmdrepair/models/neu-det.onnx \\
    --sample-dir /work/lmdrepair-train/data/neu-det/images/test --n-samples 48
# metrics above (test split in NEU-DET layout: the 161 test images with their VOC files), made with
#   for f in data/neu-det/images/test/*.jpg; do s=$(basename $f .jpg); cp $NEU/images/$s.jpg data/neu-det-test-voc/images/; cp $NEU/annotations/$s.xml data/neu-det-test-voc/annotations/; done
lmdrepair detect val --model neu-det /work/lmdrepair-train/data/neu-det-test-voc --out eval/neu-det-test
lmdrepair detect val --model neu-det /work/lmdrepair-train/data/neu-det/data.yaml --split val --out eval/neu-det-val
```
`/work/lmdrepair-train/ship.sh [weights]` does export, test reference (`tests/detect/data/make_neu_ref.py`),
the tests and both evaluations; `write_card.py` regenerates this page.

### Speed on a stitched map (`bench/detect_bench.py`, 2362×5120, 2 onnxruntime threads, 2-core VM)

| tile (map px → model px) | tiles | median time | load average during the run |
|---|---:|---:|---:|
{bench_rows}

Floor ≤ 2 s (thesis: 1.265 s on an RTX 3090, whole map letterboxed to 640 px). The network is ≈ 92 % of the
time and its cost is linear in input pixels (measured 4.2 ms per 224² tile whether batched as 32 × 224², 8 × 448²
or 4 × 640²), so the tile count is what matters: the card's 32-px overlap (351 tiles at native scale) replaced a
quarter-tile 56-px overlap (434 tiles, 2.07 s). Overlap only needs to hold the small defects that would
otherwise be cut; larger ones are merged across seams. Half scale (448-px tiles → 224) is about 4× cheaper. Which
scale fits a map depends on its mm/px versus NEU-DET's; `predict --tile` sets it (`--tile 0`: whole map
letterboxed, as the thesis). A static INT8 (QDQ) quantization measured 1.65× faster per pixel on this CPU
(AVX512-VNNI) but is not shipped (its accuracy has not been evaluated).

{wear_section()}
"""
(MAIN / "docs/models.md").write_text(card)
print("wrote docs/models.md")
