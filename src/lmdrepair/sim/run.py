"""Run API of the virtual cell: inspection runs and ToF scans, their files and readers.

Inspection run folder (what a real cell's export is converted into)::

    run.json        camera intrinsics/distortion, fps, per-cycle camera pose and files
    angle_log.csv   cycle,frame,timestamp_s,angle_deg   (encoder angle at each frame)
    cycle_00.avi    MJPG video of cycle 0 (OpenCV-readable), or
    cycle_00/       frame_00000.png ... with ``frames="png"``

ToF readings CSV: ``timestamp_s,segment,x_mm,y_mm,z_mm,w_deg,p_deg,r_deg,
positioner_deg,distance_mm,valid`` (distance empty/NaN where invalid).

World frame = positioner frame; the part turns about Z by the positioner
angle (``p_world = Rz(angle) p_part``); the camera pose is in the world frame.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lmdrepair.errors import InputError, ParameterError
from lmdrepair.io.atomic import atomic_output_dir, atomic_write_text
from lmdrepair.geometry.frames import pose_from_xyzwpr, xyzwpr_from_pose
from lmdrepair.sim.camera import Camera, radial_pose
from lmdrepair.sim.config import CameraConfig, CameraTarget, InspectionPlan, ScanCycle
from lmdrepair.sim.positioner import simulate_rotation
from lmdrepair.sim.render import Renderer, Scene
from lmdrepair.sim.tof import ToFReadings
from lmdrepair.sim.workpiece import Workpiece

ANGLE_LOG_HEADER = ["cycle", "frame", "timestamp_s", "angle_deg"]
TOF_HEADER = ["timestamp_s", "segment", "x_mm", "y_mm", "z_mm", "w_deg", "p_deg", "r_deg", "positioner_deg",
              "distance_mm", "valid"]


def camera_pose_for(target: CameraTarget, part: Workpiece) -> np.ndarray:
    """4x4 world pose of a cycle's camera (radial at ``working_distance_mm`` from the nominal surface)."""
    if target.pose_xyzwpr is not None:
        return pose_from_xyzwpr(*target.pose_xyzwpr)
    return radial_pose(target.theta_deg, target.z_mm, part.radius_mm + target.working_distance_mm)


def make_inspection_plan(part: Workpiece, *, fps: float = 20.0, arc_per_frame_mm: float = 1.35,
                         camera: CameraConfig | None = None, working_distance_mm: float | None = None,
                         camera_theta_deg: float = 90.0, rotation_deg: float = -360.0,
                         seed: int = 0) -> InspectionPlan:
    """Visual scanning plan after thesis Alg. 3.1 / eq. 3.3.

    ``NS = ceil(L / FoV_long)`` cycles with the optical axis at
    ``z = FoV/2 + FoV * cycle`` (clamped inside the part), one full turn each
    at ``omega = fps * lpf / r``. The default turn is -360 deg (positioner
    ``J2 = 90 - theta``: the part angle under the camera increases).
    """
    camera = camera or CameraConfig()
    cam = Camera(camera)
    wd = working_distance_mm if working_distance_mm is not None else camera.working_distance_mm
    if not (fps > 0 and arc_per_frame_mm > 0 and wd > 0):
        raise ParameterError("make_inspection_plan: fps, arc_per_frame_mm and working distance must be > 0")
    fov_long = cam.width * wd / cam.fx  # mm covered by the image width at the working distance
    ns = max(int(math.ceil(part.length_mm / fov_long - 1e-9)), 1)
    speed = math.degrees(fps * arc_per_frame_mm / part.radius_mm)
    cycles = []
    for k in range(ns):
        z = min(fov_long / 2 + fov_long * k, part.length_mm - fov_long / 2) if part.length_mm > fov_long else \
            part.length_mm / 2
        cycles.append(ScanCycle(camera=CameraTarget(theta_deg=camera_theta_deg, z_mm=z, working_distance_mm=wd),
                                rotation_deg=rotation_deg, speed_deg_s=speed, start_angle_deg=0.0))
    return InspectionPlan(fps=fps, cycles=cycles, camera=camera, seed=seed)


@dataclass
class InspectionResult:
    out_dir: Path
    n_frames: int
    render_s: float


def run_inspection(part: Workpiece, plan: InspectionPlan, out_dir: str | os.PathLike, *, frames: str = "video",
                   progress: Callable[[int, int], None] | None = None, max_frames: int | None = None,
                   ground_truth: bool = True) -> InspectionResult:
    """Execute an inspection plan; write frames + angle log + run.json into ``out_dir`` atomically.

    ``frames``: ``"video"`` (MJPG .avi per cycle) or ``"png"`` (a folder of PNGs per cycle).
    ``max_frames`` truncates each cycle (demos, tests).
    """
    import time

    if frames not in ("video", "png"):
        raise ParameterError(f"frames: use 'video' or 'png', not {frames!r}")
    camera = Camera(plan.camera)
    scene = Scene(part, lights=plan.lights)
    renderer = Renderer(scene, camera)
    logs, poses = [], []
    for ci, cyc in enumerate(plan.cycles):
        T = camera_pose_for(cyc.camera, part)
        _check_camera_outside(T, part, ci)
        poses.append(T)
        logs.append(simulate_rotation(cyc.rotation_deg, cyc.speed_deg_s, plan.positioner, fps=plan.fps,
                                      start_angle_deg=cyc.start_angle_deg, settle_s=cyc.settle_s,
                                      seed=plan.positioner.seed + 1000 * ci))
    counts = [len(lg.timestamp_s) if max_frames is None else min(len(lg.timestamp_s), max_frames) for lg in logs]
    total = sum(counts)
    done = 0
    t_render = 0.0
    with atomic_output_dir(out_dir) as stage:
        rows = []
        meta_cycles = []
        t_offset = 0.0
        for ci, (cyc, lg, T, n) in enumerate(zip(plan.cycles, logs, poses, counts)):
            name = f"cycle_{ci:02d}"
            writer = None
            if frames == "video":
                fname = f"{name}.avi"
                writer = cv2.VideoWriter(str(stage / fname), cv2.VideoWriter_fourcc(*"MJPG"), float(plan.fps),
                                         (camera.width, camera.height), bool(plan.rgb))
                if not writer.isOpened():
                    raise ParameterError("frames=video: OpenCV cannot open an MJPG writer here; use frames=png")
                writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
            else:
                fname = name
                (stage / name).mkdir()
            for k in range(n):
                t0 = time.perf_counter()
                img = renderer.render(T, float(lg.true_angle_deg[k]), rgb=plan.rgb, noise_seed=[plan.seed, ci, k])
                t_render += time.perf_counter() - t0
                if plan.rgb:
                    img = img[:, :, ::-1]
                if writer is not None:
                    writer.write(np.ascontiguousarray(img))
                else:
                    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
                    (stage / name / f"frame_{k:05d}.png").write_bytes(buf.tobytes())
                rows.append((ci, k, t_offset + float(lg.timestamp_s[k]), float(lg.angle_deg[k])))
                done += 1
                if progress:
                    progress(done, total)
            if writer is not None:
                writer.release()
            meta_cycles.append({
                "cycle": ci, "frames": fname, "n_frames": n,
                "camera_pose_world": np.round(T, 9).tolist(), "camera_xyzwpr": [round(v, 6) for v in xyzwpr_from_pose(T)],
                "camera_target": cyc.camera.model_dump(mode="json"),
                "rotation_deg": cyc.rotation_deg, "speed_deg_s": cyc.speed_deg_s,
                "start_angle_deg": cyc.start_angle_deg, "time_offset_s": t_offset,
                "command_end_s": lg.command_end_s,
            })
            t_offset += float(lg.timestamp_s[n - 1]) + 2.0 if n else 2.0
        buf = io.StringIO()
        buf.write(",".join(ANGLE_LOG_HEADER) + "\n")
        for ci, k, t, a in rows:
            buf.write(f"{ci},{k},{t:.6f},{a:.6f}\n")
        atomic_write_text(stage / "angle_log.csv", buf.getvalue())
        meta = {
            "units": {"length": "mm", "angle": "deg", "time": "s"},
            "world_frame": "positioner frame; part turns about Z: p_world = Rz(angle_deg) p_part",
            "camera_frame": "OpenCV: x right, y down, z optical axis; pose = camera-to-world",
            "part": {"name": part.cfg.name, "radius_mm": part.radius_mm, "length_mm": part.length_mm},
            "fps": plan.fps, "rgb": plan.rgb, "frames": frames,
            "camera": {"width_px": camera.width, "height_px": camera.height, "K": camera.K.tolist(),
                       "dist_k1_k2_p1_p2_k3": camera.dist.tolist(),
                       "working_distance_mm": plan.camera.working_distance_mm},
            "plan": plan.model_dump(mode="json"),
            "cycles": meta_cycles,
        }
        atomic_write_text(stage / "run.json", json.dumps(meta, indent=1))
        if ground_truth:
            atomic_write_text(stage / "ground_truth.json", json.dumps(part.ground_truth(), indent=1))
    return InspectionResult(Path(out_dir), total, t_render)


def _check_camera_outside(T: np.ndarray, part: Workpiece, cycle: int) -> None:
    o = T[:3, 3]
    if math.hypot(o[0], o[1]) <= part.radius_mm and 0 <= o[2] <= part.length_mm:
        raise ParameterError(f"cycles[{cycle}].camera: the camera centre is inside the part")


# ------------------------------------------------------------------ readers
@dataclass(frozen=True)
class AngleLogTable:
    cycle: np.ndarray
    frame: np.ndarray
    timestamp_s: np.ndarray
    angle_deg: np.ndarray

    def for_cycle(self, c: int) -> "AngleLogTable":
        m = self.cycle == c
        return AngleLogTable(self.cycle[m], self.frame[m], self.timestamp_s[m], self.angle_deg[m])


def _read_csv(path: Path, header: list[str], required: list[str]) -> dict[str, list[str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({type(exc).__name__})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise InputError(f"{path}: empty file")
    head = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in head]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (header: {','.join(head)})")
    cols: dict[str, list[str]] = {h: [] for h in head}
    for i, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        if len(r) != len(head):
            raise InputError(f"{path}: row {i} has {len(r)} fields, header has {len(head)}")
        for h, v in zip(head, r):
            cols[h].append(v.strip())
    return cols


def _floats(path: Path, cols: dict, name: str) -> np.ndarray:
    try:
        return np.array([float(v) if v != "" else np.nan for v in cols[name]], dtype=float)
    except ValueError:
        raise InputError(f"{path}: column {name} holds a non-numeric value") from None


def read_angle_log(path: str | os.PathLike) -> AngleLogTable:
    """Read ``angle_log.csv`` (``cycle`` and ``frame`` optional; timestamps must not decrease)."""
    path = Path(path)
    cols = _read_csv(path, ANGLE_LOG_HEADER, ["timestamp_s", "angle_deg"])
    t = _floats(path, cols, "timestamp_s")
    a = _floats(path, cols, "angle_deg")
    n = len(t)
    if n == 0:
        raise InputError(f"{path}: no rows")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
        raise InputError(f"{path}: timestamp_s/angle_deg must be finite numbers")
    cyc = _floats(path, cols, "cycle").astype(int) if "cycle" in cols else np.zeros(n, int)
    frm = _floats(path, cols, "frame").astype(int) if "frame" in cols else np.arange(n)
    if np.any(np.diff(t) < 0):
        raise InputError(f"{path}: timestamps decrease")
    return AngleLogTable(cyc, frm, t, a)


def iter_frames(path: str | os.PathLike, grey: bool = True) -> Iterator[np.ndarray]:
    """Frames of a video file or a folder of images (sorted by name), as uint8 arrays."""
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif",
                                                                       ".tiff"))
        if not files:
            raise InputError(f"{path}: no image files")
        for f in files:
            img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
            if img is None:
                raise InputError(f"{f}: not a readable image")
            yield img
        return
    if not path.exists():
        raise InputError(f"{path}: file not found")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: OpenCV cannot open this video")
    try:
        n = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            n += 1
            if grey and img.ndim == 3:
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            yield img
        if n == 0:
            raise InputError(f"{path}: video has no frames")
    finally:
        cap.release()


@dataclass(frozen=True)
class InspectionRun:
    """A read inspection run folder."""

    folder: Path
    meta: dict
    angle_log: AngleLogTable

    @property
    def camera(self) -> Camera:
        p = self.meta["plan"]["camera"]
        return Camera(CameraConfig.model_validate(p))

    def camera_pose(self, cycle: int) -> np.ndarray:
        return np.array(self.meta["cycles"][cycle]["camera_pose_world"], float)

    def frames(self, cycle: int, grey: bool = True) -> Iterator[np.ndarray]:
        return iter_frames(self.folder / self.meta["cycles"][cycle]["frames"], grey=grey)

    @property
    def n_cycles(self) -> int:
        return len(self.meta["cycles"])


def read_inspection_run(folder: str | os.PathLike) -> InspectionRun:
    """Read ``run.json`` + ``angle_log.csv`` of an inspection run folder."""
    folder = Path(folder)
    mp = folder / "run.json"
    try:
        meta = json.loads(mp.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{mp}: file not found") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{mp}: not valid JSON ({type(exc).__name__})") from None
    if "cycles" not in meta:
        raise InputError(f"{mp}: no 'cycles' entry")
    return InspectionRun(folder, meta, read_angle_log(folder / "angle_log.csv"))


def tof_readings_csv(r: ToFReadings) -> str:
    buf = io.StringIO()
    buf.write(",".join(TOF_HEADER) + "\n")
    for i in range(len(r.timestamp_s)):
        x, y, z, w, p, rr = r.pose_xyzwpr[i]
        d = "" if not r.valid[i] else f"{r.distance_mm[i]:.6f}"
        buf.write(f"{r.timestamp_s[i]:.6f},{int(r.segment[i])},{x:.6f},{y:.6f},{z:.6f},{w:.6f},{p:.6f},{rr:.6f},"
                  f"{r.positioner_deg[i]:.6f},{d},{int(bool(r.valid[i]))}\n")
    return buf.getvalue()


def write_tof_readings(path: str | os.PathLike, r: ToFReadings) -> Path:
    """Write ToF readings CSV atomically."""
    return atomic_write_text(path, tof_readings_csv(r))


def read_tof_readings(path: str | os.PathLike) -> ToFReadings:
    """Read a ToF readings CSV (``segment`` and ``positioner_deg`` optional)."""
    path = Path(path)
    req = ["timestamp_s", "x_mm", "y_mm", "z_mm", "w_deg", "p_deg", "r_deg", "distance_mm", "valid"]
    cols = _read_csv(path, TOF_HEADER, req)
    n = len(cols["timestamp_s"])
    if n == 0:
        raise InputError(f"{path}: no rows")
    f = {k: _floats(path, cols, k) for k in req}
    valid = f["valid"].astype(bool) & np.isfinite(f["distance_mm"])
    seg = _floats(path, cols, "segment").astype(int) if "segment" in cols else np.zeros(n, int)
    ang = _floats(path, cols, "positioner_deg") if "positioner_deg" in cols else np.zeros(n)
    pose = np.column_stack([f[k] for k in ("x_mm", "y_mm", "z_mm", "w_deg", "p_deg", "r_deg")])
    return ToFReadings(f["timestamp_s"], seg, pose, ang, np.where(valid, f["distance_mm"], np.nan), valid)
