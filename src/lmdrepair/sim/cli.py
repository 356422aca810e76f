"""`lmdrepair sim ...` subcommands (virtual cell)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(help="Virtual repair cell: synthetic parts, camera renders, ToF scans.", no_args_is_help=True)

PART_HELP = "part: a preset (case1, case2, small), a part YAML, or a make-part folder"


def load_part(spec: str):
    """Workpiece from a preset name, a part YAML file or a folder holding part.yaml."""
    from lmdrepair.errors import InputError
    from lmdrepair.sim.config import PartConfig, load_yaml_model
    from lmdrepair.sim.presets import PRESET_NAMES, preset_part
    from lmdrepair.sim.workpiece import Workpiece

    if spec in PRESET_NAMES:
        return Workpiece(preset_part(spec))
    p = Path(spec)
    if p.is_dir():
        p = p / "part.yaml"
    if not p.exists():
        raise InputError(f"{spec}: not a preset ({', '.join(PRESET_NAMES)}) nor an existing part file")
    return Workpiece(load_yaml_model(PartConfig, p))


@app.command("make-part")
def make_part(
    preset: Optional[str] = typer.Argument(None, help="case1, case2 or small"),
    out: Path = typer.Option(..., "--out", "-o", help="output folder"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="part YAML instead of a preset"),
    mesh: str = typer.Option("stl", help="mesh format: stl, ply or none"),
    mesh_resolution_mm: float = typer.Option(1.0, help="mesh grid spacing, mm"),
) -> None:
    """Write part.yaml, ground_truth.json and a mesh of a preset or configured part."""
    from lmdrepair.errors import ParameterError
    from lmdrepair.io.atomic import atomic_output_dir, atomic_write_text
    from lmdrepair.sim.config import PartConfig, dump_yaml_model, load_yaml_model
    from lmdrepair.sim.presets import preset_part
    from lmdrepair.sim.workpiece import Workpiece

    if (preset is None) == (config is None):
        raise ParameterError("make-part: give a preset name or --config, not both")
    if mesh not in ("stl", "ply", "none"):
        raise ParameterError(f"--mesh: use stl, ply or none, not {mesh!r}")
    cfg = preset_part(preset) if preset else load_yaml_model(PartConfig, config)
    part = Workpiece(cfg)
    with atomic_output_dir(out) as stage:
        atomic_write_text(stage / "part.yaml", dump_yaml_model(cfg))
        atomic_write_text(stage / "ground_truth.json", json.dumps(part.ground_truth(), indent=1))
        if mesh != "none":
            part.write_mesh(stage / f"part.{mesh}", mesh_resolution_mm)
    typer.echo(f"wrote {out} ({len(part.features)} defect(s))")


@app.command("plan-inspection")
def plan_inspection(
    part: str = typer.Option(..., "--part", "-p", help=PART_HELP),
    out: Path = typer.Option(..., "--out", "-o", help="plan YAML to write"),
    fps: float = typer.Option(20.0, help="camera frame rate"),
    arc_per_frame_mm: float = typer.Option(1.35, help="arc length per frame (eq. 3.3), mm"),
    working_distance_mm: float = typer.Option(800.0, help="camera to surface, mm"),
) -> None:
    """Write a default visual scanning plan (thesis Alg. 3.1) for a part."""
    from lmdrepair.io.atomic import atomic_write_text
    from lmdrepair.sim.config import dump_yaml_model
    from lmdrepair.sim.run import make_inspection_plan

    plan = make_inspection_plan(load_part(part), fps=fps, arc_per_frame_mm=arc_per_frame_mm,
                                working_distance_mm=working_distance_mm)
    atomic_write_text(out, dump_yaml_model(plan))
    typer.echo(f"wrote {out} ({len(plan.cycles)} cycle(s))")


@app.command("inspect")
def inspect(
    part: str = typer.Option(..., "--part", "-p", help=PART_HELP),
    out: Path = typer.Option(..., "--out", "-o", help="run folder"),
    plan: Optional[Path] = typer.Option(None, "--plan", help="inspection plan YAML (default: plan-inspection's)"),
    frames: str = typer.Option("video", help="video (MJPG .avi per cycle) or png"),
    max_frames: Optional[int] = typer.Option(None, help="keep only the first N frames per cycle"),
    rgb: Optional[bool] = typer.Option(None, "--rgb/--grey", help="colour or grey frames (default: plan's)"),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Execute an inspection plan: frames + angle_log.csv + run.json."""
    from lmdrepair.errors import ParameterError
    from lmdrepair.sim.config import InspectionPlan, load_yaml_model
    from lmdrepair.sim.run import make_inspection_plan, run_inspection

    wp = load_part(part)
    pl = load_yaml_model(InspectionPlan, plan) if plan else make_inspection_plan(wp)
    if rgb is not None:
        pl = pl.model_copy(update={"rgb": rgb})
    if max_frames is not None and max_frames < 1:
        raise ParameterError("--max-frames must be >= 1")

    def progress(done: int, total: int) -> None:
        if not quiet and (done % 50 == 0 or done == total):
            typer.echo(f"\r{done}/{total} frames", nl=done == total, err=True)

    res = run_inspection(wp, pl, out, frames=frames, progress=progress, max_frames=max_frames)
    if not quiet:
        fps = res.n_frames / res.render_s if res.render_s > 0 else float("inf")
        typer.echo(f"wrote {out}: {res.n_frames} frames, render {fps:.1f} frames/s")


@app.command("render")
def render(
    part: str = typer.Option(..., "--part", "-p", help=PART_HELP),
    out: Path = typer.Option(..., "--out", "-o", help="image file (.png)"),
    camera_theta_deg: float = typer.Option(90.0, help="world angle of the camera"),
    camera_z_mm: Optional[float] = typer.Option(None, help="axial position of the camera (default: mid part)"),
    working_distance_mm: float = typer.Option(800.0, help="camera to nominal surface, mm"),
    part_angle_deg: float = typer.Option(0.0, help="positioner angle (part turned about Z)"),
    rgb: bool = typer.Option(False, "--rgb/--grey"),
    seed: int = typer.Option(0, help="sensor noise seed"),
) -> None:
    """Render one camera frame of a part."""
    import cv2

    from lmdrepair.io.atomic import atomic_write_bytes
    from lmdrepair.sim.camera import Camera, radial_pose
    from lmdrepair.sim.render import Renderer, Scene

    wp = load_part(part)
    z = wp.length_mm / 2 if camera_z_mm is None else camera_z_mm
    r = Renderer(Scene(wp), Camera())
    img = r.render(radial_pose(camera_theta_deg, z, wp.radius_mm + working_distance_mm), part_angle_deg, rgb=rgb,
                   noise_seed=seed)
    ok, buf = cv2.imencode(out.suffix or ".png", img[:, :, ::-1] if rgb else img)
    atomic_write_bytes(out, buf.tobytes())
    typer.echo(f"wrote {out}")


@app.command("tof-scan")
def tof_scan(
    part: str = typer.Option(..., "--part", "-p", help=PART_HELP),
    out: Path = typer.Option(..., "--out", "-o", help="readings CSV"),
    plan: Optional[Path] = typer.Option(None, "--plan", help="ToF scan plan YAML"),
    box: Optional[str] = typer.Option(None, help="zigzag over 'theta_min,theta_max,z_min,z_max' (deg, mm) "
                                                 "instead of a plan"),
    step_mm: float = typer.Option(5.0, help="zigzag trace spacing, mm"),
    standoff_mm: float = typer.Option(300.0, help="zigzag sensor to nominal surface, mm"),
    cloud: Optional[Path] = typer.Option(None, help="also write the valid points (part frame) here (.ply/.pcd/...)"),
    seed: int = typer.Option(0, help="noise seed"),
) -> None:
    """Execute a ToF scan plan; write readings CSV (and optionally the point cloud)."""
    from lmdrepair.errors import ParameterError
    from lmdrepair.io.pointcloud import write_point_cloud
    from lmdrepair.sim.config import ToFScanPlan, load_yaml_model
    from lmdrepair.sim.run import write_tof_readings
    from lmdrepair.sim.tof import run_tof_plan, zigzag_tof_plan

    wp = load_part(part)
    if (plan is None) == (box is None):
        raise ParameterError("tof-scan: give --plan or --box")
    if plan is not None:
        pl = load_yaml_model(ToFScanPlan, plan)
    else:
        try:
            t0, t1, z0, z1 = (float(v) for v in box.split(","))
        except ValueError:
            raise ParameterError(f"--box: expected 4 comma-separated numbers, got {box!r}") from None
        pl = zigzag_tof_plan(wp, t0, t1, z0, z1, step_mm=step_mm, standoff_mm=standoff_mm)
    rd = run_tof_plan(wp, pl, seed=seed)
    write_tof_readings(out, rd)
    if cloud is not None:
        write_point_cloud(cloud, rd.points_part_frame())
    typer.echo(f"wrote {out}: {len(rd.valid)} readings, {int(rd.valid.sum())} valid")


@app.command("surface-map")
def surface_map(
    part: str = typer.Option(..., "--part", "-p", help=PART_HELP),
    out: Path = typer.Option(..., "--out", "-o", help="output folder"),
    px_per_mm: float = typer.Option(6.08, help="map resolution along arc and axis"),
    seed: int = typer.Option(0, help="look/lighting seed"),
    vary: bool = typer.Option(True, "--vary/--no-vary", help="draw texture and lighting from the seed"),
    rgb: bool = typer.Option(False, "--rgb/--grey"),
) -> None:
    """Render the unwrapped surface map with per-defect masks and polygons."""
    import cv2
    import numpy as np

    from lmdrepair.io.atomic import atomic_output_dir, atomic_write_bytes, atomic_write_text
    from lmdrepair.sim.surface_map import render_surface_map

    wp = load_part(part)
    m = render_surface_map(wp, px_per_mm, seed=seed, vary=vary, rgb=rgb)
    labels = np.zeros(m.image.shape[:2], np.uint16)
    for i, mk in enumerate(m.masks):
        labels[mk & (labels == 0)] = i + 1
    with atomic_output_dir(out) as stage:
        atomic_write_bytes(stage / "map.png", cv2.imencode(".png", m.image[:, :, ::-1] if rgb else m.image)[1].tobytes())
        atomic_write_bytes(stage / "labels.png", cv2.imencode(".png", labels)[1].tobytes())
        atomic_write_text(stage / "annotations.json", json.dumps(m.annotations(), indent=1))
    typer.echo(f"wrote {out}: {m.image.shape[1]} x {m.image.shape[0]} px, {len(m.masks)} defect mask(s)")


@app.command("map-set")
def map_set(
    out: Path = typer.Option(..., "--out", "-o", help="output folder (images/, masks/, truth/)"),
    count: int = typer.Option(100, min=1, help="number of random parts / maps"),
    seed: int = typer.Option(0, help="first seed (map k uses seed + k for its part, look and lighting)"),
    px_per_mm: float = typer.Option(3.0, help="map resolution along arc and axis, px/mm"),
) -> None:
    """Random damaged parts rendered as unwrapped maps with instance masks (detector training / test set)."""
    from lmdrepair.progress import progress_callback
    from lmdrepair.sim.mapset import write_map_set

    with progress_callback("rendering maps") as cb:
        s = write_map_set(out, count, seed, px_per_mm, progress=cb)
    kinds = ", ".join(f"{k} {v}" for k, v in sorted(s["kinds"].items()))
    typer.echo(f"wrote {out}: {s['maps']} maps, {s['instances']} instances ({kinds})")
