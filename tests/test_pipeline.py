"""The end-to-end demo: ring replica plan, and the virtual cell from surface map to repair plan."""

import json

import pytest

from lmdrepair.cli import main


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out)]) == 0
    return out


def test_demo_writes_every_stage(demo):
    for rel in ("toolpaths.csv", "plan.json", "virtual_cell/surface_map.png", "virtual_cell/spatial_map.json",
                "virtual_cell/defects.json", "virtual_cell/defects.png", "virtual_cell/scan_vs_truth.json"):
        assert (demo / rel).is_file(), rel
    s = json.loads((demo / "virtual_cell" / "scan_vs_truth.json").read_text())
    for rep in s["repairs"]:
        for rel in ("tof_scan.pcd", "plan/toolpaths.csv", "plan/plan.json"):
            assert (demo / "virtual_cell" / f"region_{rep['region']}" / rel).is_file()


def test_virtual_cell_localizes_and_repairs_the_wear_defect(demo):
    s = json.loads((demo / "virtual_cell" / "scan_vs_truth.json").read_text())
    rows = {r["kind"]: r for r in s["localization"]}
    assert rows["wear"]["found"] and rows["wear"]["centre_error_mm"] < 3.0
    assert s["truth_found"] >= 3  # of wear, groove, ring, pits
    repaired = {rep["kind"]: rep for rep in s["repairs"]}
    assert {"wear", "groove"} <= set(repaired)  # partial-circumference damage is scanned and planned
    assert "ring" not in repaired  # a full ring is localized but not a zigzag patch
    for rep in s["repairs"]:
        # each scan saw its cavity: depth within 0.25 mm of the truth (ToF noise and the 1 mm grid)
        assert abs(rep["scanned_max_depth_mm"] - rep["truth_max_depth_mm"]) < 0.25
        assert rep["layers"] >= 1 and rep["processing_paths"] >= 1
