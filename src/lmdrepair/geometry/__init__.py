"""Shared geometry: coordinate systems, unwrapping, rotations, frames."""

from lmdrepair.geometry.coords import (
    ProcessingSystem,
    Unwrapping,
    cartesian_to_cylindrical,
    cylindrical_to_cartesian,
)
from lmdrepair.geometry.rotations import matrix_from_wpr, wpr_from_matrix

__all__ = [
    "ProcessingSystem",
    "Unwrapping",
    "cartesian_to_cylindrical",
    "cylindrical_to_cartesian",
    "matrix_from_wpr",
    "wpr_from_matrix",
]
