"""Stage 3: repair tool-path planning (thesis chapter 4).

Modules, in pipeline order: ``clean`` (point cloud cleaning), ``mesh``
(Delaunay of the unwrapped cloud), ``layers`` (layer count, slicing and
projection), ``clad`` (per-layer clad parameters), ``paths`` (clipper/face
intersection), ``interpolate`` (resampling), ``poses`` (wrap back, W/P/R, J1,
speed), ``extent`` (box and centre of the scanned damage), ``planner`` (wires
them), ``export`` (CSV/JSON/PLY), ``figures``.
"""
