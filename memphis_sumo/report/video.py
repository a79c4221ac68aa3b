"""GIF or MP4 files from rendered frames (rendering only reads state; this only writes)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from memphis_sumo.atomic import atomic_write_bytes
from memphis_sumo.errors import UserError

VIDEO_SUFFIXES = (".gif", ".mp4")


def check_video_path(path: Path | None) -> None:
    """A UserError unless `path` ends in .gif or .mp4 (checked before any episode runs)."""
    if path is not None and Path(path).suffix.lower() not in VIDEO_SUFFIXES:
        raise UserError(f"--video {path}: expected a .gif or .mp4 file name")


def write_video(frames: list[np.ndarray], path: Path, fps: int = 15) -> None:
    """Frames (H, W, 3) uint8 as a looping GIF or an MP4 (by suffix), written atomically."""
    import imageio.v3 as iio

    path = Path(path)
    check_video_path(path)
    stack = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    if path.suffix.lower() == ".gif":
        buffer = io.BytesIO()
        iio.imwrite(buffer, stack, extension=".gif", duration=1000 / fps, loop=0)
        atomic_write_bytes(path, buffer.getvalue())
        return
    h, w = stack.shape[1] // 2 * 2, stack.shape[2] // 2 * 2  # yuv420p needs even sizes
    tmp = path.with_name(f".{path.stem}.tmp.mp4")
    path.parent.mkdir(parents=True, exist_ok=True)
    import imageio.v2 as iio2  # the ffmpeg writer of imageio-ffmpeg

    try:
        with iio2.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=2) as writer:
            for frame in stack[:, :h, :w]:
                writer.append_data(frame)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)
