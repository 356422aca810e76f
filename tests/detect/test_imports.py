"""Nothing under src/ imports torch or ultralytics, except lmdrepair/detect/train.py (train, export)."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"
HEAVY = {"torch", "torchvision", "ultralytics"}
ALLOWED = {SRC / "lmdrepair" / "detect" / "train.py"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            mods.add(node.module.split(".")[0])
    return mods


def test_no_torch_outside_train():
    offenders = [str(p) for p in SRC.rglob("*.py") if p not in ALLOWED and _imports(p) & HEAVY]
    assert offenders == []


def test_train_imports_torch_only_inside_functions():
    tree = ast.parse((SRC / "lmdrepair" / "detect" / "train.py").read_text())
    top = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            top |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            top.add(node.module.split(".")[0])
    assert not top & HEAVY
