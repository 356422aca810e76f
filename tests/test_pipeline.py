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
                "virtual_cell/defects.json", "virtual_cell/defects.png", "virtual_cell/tof_scan.pcd",
                "virtual_cell/plan/toolpaths.csv", "virtual_cell/scan_vs_truth.json"):
        assert (demo / rel).is_file(), rel


def test_virtual_cell_localizes_and_repairs_the_wear_defect(demo):
    s = json.loads((demo / "virtual_cell" / "scan_vs_truth.json").read_text())
    rows = {r["kind"]: r for r in s["localization"]}
    assert rows["wear"]["found"] and rows["wear"]["centre_error_mm"] < 3.0
    assert s["truth_found"] >= 3  # of wear, groove, ring, pits
    assert s["scanned_truth_id"] == rows["wear"]["id"]  # the largest repairable region is the wear cavity
    # the scan saw the cavity: its depth within 0.25 mm of the truth (ToF noise and the 1 mm grid)
    assert abs(s["scanned_max_depth_mm"] - s["truth_max_depth_mm"]) < 0.25
    assert s["layers"] >= 1 and s["processing_paths"] >= 1
