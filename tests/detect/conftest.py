"""Shared fixtures of the detection tests (tiny files under data/)."""

from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def data_dir() -> Path:
    return DATA


VOC = """<annotation><filename>{name}.jpg</filename><size><width>{w}</width><height>{h}</height><depth>1</depth></size>
{objects}</annotation>"""
OBJ = "<object><name>{cls}</name><bndbox><xmin>{x1}</xmin><ymin>{y1}</ymin><xmax>{x2}</xmax><ymax>{y2}</ymax></bndbox></object>"


def write_voc(folder: Path, name: str, w: int, h: int, objects: list[tuple]) -> None:
    """Write ``annotations/<name>.xml`` with objects ``(cls, x1, y1, x2, y2)``."""
    (folder / "annotations").mkdir(parents=True, exist_ok=True)
    objs = "".join(OBJ.format(cls=c, x1=a, y1=b, x2=d, y2=e) for c, a, b, d, e in objects)
    (folder / "annotations" / f"{name}.xml").write_text(VOC.format(name=name, w=w, h=h, objects=objs))
