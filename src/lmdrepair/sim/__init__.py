"""Virtual repair cell: synthetic damaged parts, rendered camera, ToF sensor, positioner.

Main entry points::

    Workpiece(PartConfig) / preset_part("case1" | "case2" | "small")
    Renderer(Scene(part), Camera(CameraConfig())).render(T_world_cam, part_angle_deg)
    simulate_rotation(rotation_deg, speed_deg_s, PositionerConfig(), fps=20)
    ToFSensor(ToFConfig()).read(part, poses, angles_deg); run_tof_plan(part, ToFScanPlan)
    make_inspection_plan(part); run_inspection(part, plan, out_dir)
    read_inspection_run(dir); read_angle_log(csv); read_tof_readings(csv); iter_frames(path)
    render_surface_map(part, px_per_mm, seed=...)
"""

from lmdrepair.sim.camera import Camera, look_at, pose_from_xyzwpr, radial_pose, xyzwpr_from_pose
from lmdrepair.sim.config import (CameraConfig, InspectionPlan, PartConfig, PositionerConfig, ToFConfig,
                                  ToFScanPlan)
from lmdrepair.sim.positioner import AngleLog, simulate_rotation
from lmdrepair.sim.presets import PRESET_NAMES, preset_part
from lmdrepair.sim.render import Chessboard, Renderer, Scene
from lmdrepair.sim.run import (make_inspection_plan, read_angle_log, read_inspection_run, read_tof_readings,
                               run_inspection, iter_frames, write_tof_readings)
from lmdrepair.sim.surface_map import SurfaceMap, render_surface_map
from lmdrepair.sim.tof import ToFReadings, ToFSensor, run_tof_plan, zigzag_tof_plan
from lmdrepair.sim.workpiece import Workpiece

__all__ = [
    "AngleLog", "Camera", "CameraConfig", "Chessboard", "InspectionPlan", "PRESET_NAMES", "PartConfig",
    "PositionerConfig", "Renderer", "Scene", "SurfaceMap", "ToFConfig", "ToFReadings", "ToFScanPlan", "ToFSensor",
    "Workpiece", "iter_frames", "look_at", "make_inspection_plan", "pose_from_xyzwpr", "preset_part", "radial_pose",
    "read_angle_log", "read_inspection_run", "read_tof_readings", "render_surface_map", "run_inspection",
    "run_tof_plan", "simulate_rotation", "write_tof_readings", "xyzwpr_from_pose", "zigzag_tof_plan",
]
