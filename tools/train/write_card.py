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

Floor ≤ 2 s (thesis: 1.265 s on an RTX 3090, whole map letterboxed to 640 px). At the native pixel scale
(224-px tiles, 56-px overlap: 434 tiles, 21.8 Mpx of network input for the 12.1-Mpx map) the network alone
measured 0.34–0.44 s per input megapixel while the cores were shared with training; with the cores free the
native scale took 2.07 s, just over the floor; half scale (448-px tiles → 224, 105 tiles) is about 4× cheaper. Which scale fits a map
depends on its mm/px versus NEU-DET's; `predict --tile` sets it (`--tile 0`: whole map letterboxed, as the thesis).
A static INT8 (QDQ) quantization measured 1.65× faster per pixel on this CPU (AVX512-VNNI) but is not shipped
(its accuracy has not been evaluated).

## 2. Wear segmenter for stitched maps — not shipped yet

Depends on the virtual cell's unwrapped maps. The pipeline is in place and smoke-tested end to end on
synthetic maps (mask layout → `detect dataset` tiles with polygons → `detect train --model yolo11n-seg.yaml`
→ `detect export` → `detect predict` polygons / `detect val` box metrics).
"""
(MAIN / "docs/models.md").write_text(card)
print("wrote docs/models.md")
