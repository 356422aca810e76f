"""File formats shared by all stages: point clouds, meshes, atomic outputs."""

from lmdrepair.io.atomic import atomic_output_dir, atomic_write_bytes, atomic_write_text
from lmdrepair.io.pointcloud import read_point_cloud, write_point_cloud

__all__ = [
    "atomic_output_dir",
    "atomic_write_bytes",
    "atomic_write_text",
    "read_point_cloud",
    "write_point_cloud",
]
