"""Preview image of a rasterised track: mask, surrounding streets and their names, the circuit.

Drawn with PIL at a reduced scale (longest side about 1600 px) so it is quick even for big
rasters; a caption states the circuit, the resolution and, for the embedded map, that it is an
approximate hand-digitised map.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from memphis_sumo.track.circuit import Circuit
from memphis_sumo.track.geo import GeoTransform
from memphis_sumo.track.netdata import NetData

PREVIEW_MAX_SIDE_PX = 1600
APPROXIMATE_CAPTION = (
    "Approximate hand-digitised map (not an OSM export, not surveyed): "
    "street positions may be off by up to ~150 m"
)
_BACKGROUND = (24, 27, 33)
_OTHER_ROADS = (70, 74, 82)
_TRACK = (205, 205, 200)
_CIRCUIT = (220, 40, 40)
_START = (40, 200, 80)
_TEXT = (255, 235, 140)


def _font(size: int):
    """DejaVu Sans from matplotlib's data (located without importing matplotlib: faster)."""
    import importlib.util

    from PIL import ImageFont

    spec = importlib.util.find_spec("matplotlib")
    for base in (spec.submodule_search_locations or []) if spec else []:
        path = Path(base) / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"
        if path.is_file():
            return ImageFont.truetype(str(path), size)
    return ImageFont.load_default(size=size)


def _coverage(mask: np.ndarray, scale: int, shape: tuple[int, int]) -> np.ndarray:
    """Fraction of drivable pixels in each scale x scale block, (H/scale, W/scale) float32."""
    h, w = shape
    padded = mask
    if mask.shape != (h * scale, w * scale):
        padded = np.zeros((h * scale, w * scale), dtype=bool)
        padded[: mask.shape[0], : mask.shape[1]] = mask
    blocks = padded.reshape(h, scale, w, scale).sum(axis=(1, 3), dtype=np.uint16)
    return blocks.astype(np.float32) / (scale * scale)


def _street_labels(net: NetData, bounds: GeoTransform) -> list[tuple[str, np.ndarray, float]]:
    """(name, midpoint xy, angle deg) at the longest edge of each named street whose midpoint
    lies inside `bounds`."""
    best: dict[str, tuple[float, np.ndarray, float]] = {}
    for edge in net.road_edges():
        if not edge.name:
            continue
        shape = edge.lanes[0].shape_m
        length = edge.length_m
        if length <= best.get(edge.name, (0.0,))[0]:
            continue
        d = shape[-1] - shape[0]
        angle = math.degrees(math.atan2(d[1], d[0]))
        if angle > 90:
            angle -= 180
        elif angle <= -90:
            angle += 180
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(shape, axis=0).T))])
        i = int(np.clip(np.searchsorted(cum, cum[-1] / 2) - 1, 0, len(shape) - 2))
        t = (cum[-1] / 2 - cum[i]) / max(cum[i + 1] - cum[i], 1e-9)
        mid = shape[i] + t * (shape[i + 1] - shape[i])
        col, row = bounds.xy_to_px(mid[0], mid[1])
        if not (0 <= col < bounds.width_px and 0 <= row < bounds.height_px):
            continue
        best[edge.name] = (length, mid, angle)
    return [(name, mid, angle) for name, (_, mid, angle) in best.items()]


def render_preview(
    mask: np.ndarray,
    transform: GeoTransform,
    circuit: Circuit | None,
    net: NetData,
    title: str,
    approximate: bool,
):
    """The preview as a PIL RGB image."""
    from PIL import Image, ImageDraw

    from memphis_sumo.track.raster import drivable_parts, rasterise_parts

    scale = max(1, math.ceil(max(mask.shape) / PREVIEW_MAX_SIDE_PX))
    small = GeoTransform(
        transform.x_min_m,
        transform.y_max_m,
        transform.m_per_px * scale,
        math.ceil(transform.width_px / scale),
        math.ceil(transform.height_px / scale),
    )
    lanes, outlines = drivable_parts(net, None)
    network, _ = rasterise_parts(lanes, outlines, small.m_per_px, transform=small)
    track_a = _coverage(mask, scale, (small.height_px, small.width_px))[..., None]
    rgb = np.where(network[..., None], _OTHER_ROADS, _BACKGROUND).astype(np.float32)
    rgb = rgb * (1 - track_a) + np.array(_TRACK, dtype=np.float32) * track_a
    image = Image.fromarray(rgb.astype(np.uint8), "RGB").convert("RGBA")

    draw = ImageDraw.Draw(image)
    if circuit is not None:
        cols, rows = small.xy_to_px(circuit.centreline_m[:, 0], circuit.centreline_m[:, 1])
        draw.line(
            list(zip(cols.tolist(), rows.tolist(), strict=True)),
            fill=_CIRCUIT,
            width=3,
            joint="curve",
        )
        x0, y0, h = circuit.pose_at(0.0)
        c0, r0 = small.xy_to_px(x0, y0)
        size = max(8.0, small.width_px / 90)
        tip = (c0 + size * 1.6 * math.cos(h), r0 - size * 1.6 * math.sin(h))
        left = (c0 + size * math.cos(h + 2.4), r0 - size * math.sin(h + 2.4))
        right = (c0 + size * math.cos(h - 2.4), r0 - size * math.sin(h - 2.4))
        draw.polygon([tip, left, right], fill=_START, outline=(0, 0, 0))

    label_font = _font(max(14, min(22, small.width_px // 60)))
    for name, mid, angle in _street_labels(net, small):
        col, row = small.xy_to_px(mid[0], mid[1])
        if not (0 <= col < small.width_px and 0 <= row < small.height_px):
            continue
        # beside the road, not on it: shift along the street's left normal in the image
        shift = label_font.size * 0.9 + 4
        col -= shift * math.sin(math.radians(angle))
        row -= shift * math.cos(math.radians(angle))
        box = label_font.getbbox(name)
        text = Image.new("RGBA", (box[2] - box[0] + 8, box[3] - box[1] + 8), (0, 0, 0, 0))
        ImageDraw.Draw(text).text(
            (4 - box[0], 4 - box[1]),
            name,
            font=label_font,
            fill=_TEXT,
            stroke_width=2,
            stroke_fill=(0, 0, 0),
        )
        text = text.rotate(angle, expand=True, resample=Image.Resampling.BICUBIC)
        pos = (int(col - text.width / 2), int(row - text.height / 2))
        pos = (
            min(max(pos[0], 0), max(image.width - text.width, 0)),
            min(max(pos[1], 0), max(image.height - text.height, 0)),
        )
        image.alpha_composite(text, dest=pos)

    return _with_caption(image.convert("RGB"), small, circuit, title, approximate, transform)


def _with_caption(image, small: GeoTransform, circuit, title, approximate, transform):
    from PIL import Image, ImageDraw

    font = _font(max(13, min(20, image.width // 80)))
    lines = [title]
    detail = f"{transform.width_px} x {transform.height_px} px at {transform.m_per_px:g} m/px"
    if circuit is not None:
        detail = f"circuit {circuit.length_m:.0f} m (red, green arrow = start)  |  " + detail
    lines.append(detail)
    if approximate:
        lines.append(APPROXIMATE_CAPTION)
    line_h = font.getbbox("Ag")[3] + 6
    bar = Image.new("RGB", (image.width, line_h * len(lines) + 16), (10, 10, 12))
    d = ImageDraw.Draw(bar)
    for i, text in enumerate(lines):
        colour = (255, 170, 60) if approximate and text == APPROXIMATE_CAPTION else (235, 235, 235)
        d.text((10, 8 + i * line_h), text, font=font, fill=colour)
    # scale bar: 100 m (or 500 m on big maps)
    metres = 100 if small.width_px * small.m_per_px < 4000 else 500
    length_px = metres / small.m_per_px
    x1 = image.width - 20
    d.line([(x1 - length_px, 12), (x1, 12)], fill=(235, 235, 235), width=3)
    d.text((x1 - length_px, 18), f"{metres} m", font=font, fill=(235, 235, 235))
    out = Image.new("RGB", (image.width, image.height + bar.height))
    out.paste(image, (0, 0))
    out.paste(bar, (0, image.height))
    return out
