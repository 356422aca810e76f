"""`lmdrepair inspect ...` subcommands (stage 2: mapping and localization)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(help="Stage 2: localize damage on unwrapped surface maps.", no_args_is_help=True)


def _find_spatial_map(image: Path) -> Path:
    from lmdrepair.errors import InputError

    for cand in (image.with_suffix(".json"), image.parent / "annotations.json", image.parent / "spatial_map.json"):
        if cand.is_file():
            return cand
    raise InputError(f"{image}: no spatial map given (--spatial-map) and none beside it "
                     f"({image.with_suffix('.json').name}, annotations.json or spatial_map.json)")


@app.command()
def localize(
    image: Path = typer.Argument(..., help="Unwrapped surface map (PNG/JPG; columns = theta, rows = z)."),
    out: Path = typer.Option(..., "--out", "-o", help="defects JSON to write (+ annotated PNG beside it)."),
    spatial_map: Optional[Path] = typer.Option(None, help="Spatial map JSON (px_per_mm, radius_mm, theta0_deg, "
                                               "z0_mm, width_px, height_px); default: found beside the image."),
    model: str = typer.Option("wear", help="Shipped model name or .onnx path."),
    conf: Optional[float] = typer.Option(None, help="Score threshold (default: the model's operating threshold)."),
    max_arc_mm: Optional[float] = typer.Option(None, help="Repairable regions are at most this long along the arc, "
                                               "mm (default: half the circumference)."),
    max_axial_mm: Optional[float] = typer.Option(None, help="... and at most this long along the axis, mm."),
) -> None:
    """Detect damage on the whole map and give each region in (r, theta, z) and part-frame xyz."""
    from lmdrepair.detect import registry
    from lmdrepair.detect.imageio import read_image
    from lmdrepair.inspect.localize import defects_document, localize_map, write_localization
    from lmdrepair.inspect.spatial_map import read_spatial_map

    smap = read_spatial_map(spatial_map or _find_spatial_map(image))
    det = registry.load(model)
    img = read_image(image)
    dets, defects = localize_map(img, smap, det, conf, max_arc_mm, max_axial_mm)
    doc = defects_document(defects, smap, str(model), det.conf if conf is None else conf, str(image))
    write_localization(out, img, dets, defects, doc, det.names)
    for d in defects:
        typer.echo(f"defect {d.index}: score {d.score:.2f}, theta {d.theta_min_deg:.1f}..{d.theta_max_deg:.1f} deg, "
                   f"z {d.z_min_mm:.1f}..{d.z_max_mm:.1f} mm, centre ({d.centre_rtz[0]:.1f}, {d.centre_rtz[1]:.1f} deg, "
                   f"{d.centre_rtz[2]:.1f}), {d.arc_length_mm:.1f} x {d.axial_length_mm:.1f} mm, "
                   f"{'repairable' if d.repairable else 'NOT repairable: ' + d.reason}")
    typer.echo(f"wrote {out}: {len(defects)} defect(s)")
