"""Frames of the track env: mask, centreline, trail, sensor rays, car and obstacles (numpy + PIL).

Rendering only reads a `RenderState` snapshot; observations never come from here. `TrackRenderer`
makes `rgb_array` frames (H, W, 3) uint8 and shows them in a pygame window for `human` mode.
Views: `full` (the whole raster scaled to `size_px` on its longest side) or `follow` (a window
on the car at 3 screen pixels per raster pixel).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

ROAD_RGB = (92, 92, 96)
OFF_RGB = (24, 36, 26)
CENTRE_RGB = (150, 140, 60)
TRAIL_RGB = (80, 170, 255)
RAY_RGB = (255, 220, 60)
HIT_RGB = (255, 80, 60)
CAR_RGB = (250, 250, 250)
CRASH_RGB = (255, 40, 40)
OBSTACLE_RGB = (255, 150, 40)
FOLLOW_ZOOM = 3.0  # screen px per raster px in the follow view


@dataclass(frozen=True)
class RenderState:
    """What a frame shows, all in raster pixels (x = column, y = row)."""

    pose_px: tuple[float, float, float]
    half_length_px: float
    half_width_px: float
    sensor_offset_px: float
    ray_angles_rad: np.ndarray
    ray_lengths_px: np.ndarray
    trail_px: np.ndarray  # (T, 2)
    obstacles: np.ndarray  # (K, 5)
    collided: bool = False
    text: str = ""


def car_render_state(
    world, i: int, ray_lengths_px: np.ndarray, trail_px: np.ndarray, obstacles: np.ndarray
) -> RenderState:
    """Snapshot of car `i` of a `sim.world.CarWorld` for a frame (copies: later steps leave it)."""
    from memphis_sumo.sim import batch

    s = world.state[i]
    p = world.kernel_params
    return RenderState(
        pose_px=(float(s[batch.X]), float(s[batch.Y]), float(s[batch.H])),
        half_length_px=float(p[batch.P_HALF_LENGTH_PX]),
        half_width_px=float(p[batch.P_HALF_WIDTH_PX]),
        sensor_offset_px=float(p[batch.P_SENSOR_OFFSET_PX]),
        ray_angles_rad=world.angles.copy(),
        ray_lengths_px=ray_lengths_px,
        trail_px=np.asarray(trail_px, dtype=np.float64).reshape(-1, 2),
        obstacles=np.asarray(obstacles, dtype=np.float64).reshape(-1, 5).copy(),
        collided=int(world.istate[i, batch.CTYPE]) != batch.COLLISION_NONE,
    )


def rect_corners(cx: float, cy: float, h: float, hl: float, hw: float) -> list[tuple[float, float]]:
    """Corners of an oriented rectangle in pixel space (heading CCW in the world)."""
    ux, uy = math.cos(h), -math.sin(h)
    vx, vy = -uy, ux
    return [
        (cx + a * hl * ux + b * hw * vx, cy + a * hl * uy + b * hw * vy)
        for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))
    ]


def mask_rgb(mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 picture of the mask: road grey, off-road dark."""
    out = np.empty((*mask.shape, 3), dtype=np.uint8)
    out[:] = OFF_RGB
    out[mask] = ROAD_RGB
    return out


class TrackRenderer:
    """Draws RenderStates over a precomputed picture of the track; owns the pygame window."""

    def __init__(
        self,
        mask: np.ndarray,
        view: str = "full",
        size_px: int = 720,
        centreline_px: np.ndarray | None = None,
        fps: int = 30,
    ) -> None:
        self.view = view
        self.size_px = int(size_px)
        self.fps = fps
        self.height, self.width = mask.shape
        base = Image.fromarray(mask_rgb(np.asarray(mask, dtype=bool)))
        if centreline_px is not None and len(centreline_px) > 1:
            ImageDraw.Draw(base).line(
                [tuple(p) for p in np.asarray(centreline_px)], fill=CENTRE_RGB
            )
        self._base_full = base
        if view == "full":
            self.scale = self.size_px / max(self.height, self.width)
            size = (max(1, round(self.width * self.scale)), max(1, round(self.height * self.scale)))
            resample = Image.Resampling.BOX if self.scale < 1 else Image.Resampling.NEAREST
            self._base = base.resize(size, resample)
        else:
            self.scale = FOLLOW_ZOOM
            self._base = None
        self._screen = None
        self._clock = None

    # -- frames -------------------------------------------------------------------------------
    def frame(self, st: RenderState) -> np.ndarray:
        """An (H, W, 3) uint8 frame of `st`."""
        x, y, h = st.pose_px
        if self.view == "full":
            img = self._base.copy()
            ox = oy = 0.0
        else:
            win = self.size_px / self.scale
            ox, oy = x - win / 2, y - win / 2
            box = (round(ox), round(oy), round(ox + win), round(oy + win))
            ox, oy = float(box[0]), float(box[1])
            img = Image.new("RGB", (box[2] - box[0], box[3] - box[1]), OFF_RGB)
            img.paste(self._base_full, (-box[0], -box[1]))
            img = img.resize((self.size_px, self.size_px), Image.Resampling.NEAREST)
        s = self.scale

        def to_screen(px: float, py: float) -> tuple[float, float]:
            return ((px - ox) * s, (py - oy) * s)

        draw = ImageDraw.Draw(img)
        width = max(1, round(s * 0.6))
        if len(st.trail_px) > 1:
            draw.line([to_screen(px, py) for px, py in st.trail_px], fill=TRAIL_RGB, width=width)
        sx = x + st.sensor_offset_px * math.cos(h)
        sy = y - st.sensor_offset_px * math.sin(h)
        for a, d in zip(st.ray_angles_rad, st.ray_lengths_px, strict=False):
            ex = sx + d * math.cos(h + a)
            ey = sy - d * math.sin(h + a)
            p0, p1 = to_screen(sx, sy), to_screen(ex, ey)
            draw.line([p0, p1], fill=RAY_RGB, width=1)
            r = max(1.5, s * 0.8)
            draw.ellipse([p1[0] - r, p1[1] - r, p1[0] + r, p1[1] + r], fill=HIT_RGB)
        for ob in st.obstacles:
            draw.polygon([to_screen(*c) for c in rect_corners(*ob)], fill=OBSTACLE_RGB)
        # the car, drawn at least a few screen pixels big so it stays visible when zoomed out
        grow = max(1.0, 3.0 / max(s * st.half_width_px, 1e-9))
        car = rect_corners(x, y, h, st.half_length_px * grow, st.half_width_px * grow)
        draw.polygon([to_screen(*c) for c in car], fill=CRASH_RGB if st.collided else CAR_RGB)
        if st.text:
            draw.text((6, 4), st.text, fill=(255, 255, 255))
        return np.asarray(img, dtype=np.uint8)

    # -- window -------------------------------------------------------------------------------
    def show(self, frame: np.ndarray, caption: str = "") -> None:
        """Blit a frame into the pygame window (opened on first use), at most `fps` per second."""
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        if self._screen is None:
            pygame.display.init()  # display only: no audio device needed
            self._screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            self._clock = pygame.time.Clock()
        if caption:
            pygame.display.set_caption(f"memphis-sumo: {caption}")
        surf = pygame.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        self._screen.blit(surf, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            import pygame

            pygame.display.quit()
            self._screen = None


def renderer_for(world, config) -> TrackRenderer:
    """The renderer an env's `render()` uses: its world's mask and centreline, its config's view."""
    return TrackRenderer(
        world.mask,
        view=config.render_view,
        size_px=config.render_size_px,
        centreline_px=world.centre_px,
        fps=config.render_fps,
    )
