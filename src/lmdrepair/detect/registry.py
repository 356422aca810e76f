"""Shipped models: ``--model NAME`` resolves ``lmdrepair/models/NAME.onnx`` (+ ``NAME.json``)."""

from __future__ import annotations

from pathlib import Path

from lmdrepair.errors import InputError

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"


def available() -> list[str]:
    """Names of the shipped ONNX detectors, sorted (a card's second-stage ``*-verify.onnx`` and ensemble ``*-member.onnx`` are parts of its model)."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.onnx") if not p.stem.endswith(("-verify", "-member")))


def resolve(model: str | Path) -> Path:
    """A path to an existing file, or a shipped model name → its ONNX file.

    Raises :class:`InputError` naming the model when it is neither.
    """
    p = Path(model)
    if p.is_file():
        return p
    shipped = MODELS_DIR / f"{model}.onnx"
    if shipped.is_file():
        return shipped
    if p.suffix or "/" in str(model):
        raise InputError(f"{p}: no such model file")
    names = ", ".join(available()) or "none"
    raise InputError(f"--model {model}: neither a file nor a shipped model (shipped: {names})")


def load(model: str | Path, threads: int | None = None):
    """Resolve and open a model as :class:`lmdrepair.detect.onnx.OnnxDetector`."""
    from lmdrepair.detect.onnx import OnnxDetector

    return OnnxDetector(resolve(model), threads=threads)
