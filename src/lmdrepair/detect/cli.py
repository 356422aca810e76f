"""`lmdrepair detect ...` subcommands (defect detection)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(help="Defect detection: datasets, training, validation, prediction, export.", no_args_is_help=True)


def _fractions(text: str) -> list[float]:
    from lmdrepair.errors import ParameterError

    try:
        fr = [float(v) for v in text.split(",")]
    except ValueError:
        raise ParameterError(f"--split {text!r}: give three comma-separated fractions, e.g. 0.7,0.2,0.1") from None
    if len(fr) != 3:
        raise ParameterError(f"--split {text!r}: give three comma-separated fractions, e.g. 0.7,0.2,0.1")
    return fr


@app.command()
def dataset(
    src: Path = typer.Argument(..., help="NEU-DET layout (images/ + annotations/*.xml) or mask layout (images/ + masks/)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (YOLO layout, data.yaml, split.json)."),
    split: str = typer.Option("0.7,0.2,0.1", help="train,val,test fractions."),
    seed: int = typer.Option(0, help="Seed of the split."),
    classes: Optional[str] = typer.Option(None, help="Comma-separated class names (default: from the data)."),
    tile: int = typer.Option(640, help="Mask layout: tile size, px."),
    overlap: int = typer.Option(64, help="Mask layout: tile overlap, px."),
) -> None:
    """Convert a labelled folder to a YOLO dataset with a seeded stratified split."""
    from lmdrepair.detect import dataset as ds
    from lmdrepair.errors import InputError

    fr = _fractions(split)
    names = [c.strip() for c in classes.split(",")] if classes else None
    if (src / "masks").is_dir() and not (src / "annotations").is_dir():
        summary = ds.convert_masks(src, out, fr, seed, names or ("damage",), tile, overlap)
    elif (src / "annotations").is_dir() or (src / "images").is_dir():
        summary = ds.convert_voc(src, out, fr, seed, names)
    else:
        raise InputError(f"{src}: neither NEU-DET layout (images/ + annotations/) nor mask layout (images/ + masks/)")
    typer.echo(f"{out}: {summary['task']} dataset, {len(summary['classes'])} classes, " +
               ", ".join(f"{k} {v}" for k, v in summary["counts"].items()))


@app.command()
def train(
    data: Path = typer.Argument(..., help="data.yaml written by `lmdrepair detect dataset`."),
    project: Path = typer.Option(Path("runs/detect"), help="Folder of runs."),
    name: str = typer.Option("run", help="Run name (subfolder of --project)."),
    model: str = typer.Option("yolo11n.yaml", help="Model YAML (yolo11n.yaml, yolo11n-seg.yaml, ...); built from scratch."),
    epochs: int = typer.Option(100, min=1),
    imgsz: int = typer.Option(224, min=32),
    batch: int = typer.Option(16, min=1),
    seed: int = typer.Option(0),
    device: str = typer.Option("cpu", help="cpu, or a CUDA index such as 0."),
    workers: int = typer.Option(2, min=0),
    threads: Optional[int] = typer.Option(None, help="torch CPU threads (default: all cores)."),
    resume: bool = typer.Option(False, "--resume", help="Continue <project>/<name>/weights/last.pt."),
) -> None:
    """Train a YOLO detector/segmenter from its YAML, offline (needs `lmdrepair[train]`)."""
    from lmdrepair.detect import train as tr

    run = tr.train(data, project, name, model, epochs, imgsz, batch, seed, device, workers, resume=resume,
                   threads=threads)
    typer.echo(f"{run}: training done (weights/best.pt, weights/last.pt, lmdrepair_run.json)")
