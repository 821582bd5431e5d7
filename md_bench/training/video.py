"""Video files and TensorBoard videos from uint8 frames [T, H, W, 3], with no new hard dependency.

GIF is written with Pillow (installed with matplotlib); MP4 needs imageio with imageio-ffmpeg. TensorBoard's
``add_video`` needs moviepy; without it the video goes to TensorBoard as one image grid of evenly spaced
frames (``add_image``), and the full video is still in the run directory.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

from md_bench.errors import UserError

__all__ = ["FORMATS", "check_format", "frame_grid", "log_video", "read_gif", "write_video"]

FORMATS = ("gif", "mp4")
_FRAME_MS = "md-bench frame_ms="


def _have(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def check_format(fmt: str) -> None:
    """Raise a one-line UserError when ``fmt`` cannot be written here."""
    if fmt not in FORMATS:
        raise UserError(f"unknown video format {fmt!r}; allowed: {', '.join(FORMATS)}")
    if fmt == "mp4" and not (_have("imageio") and _have("imageio_ffmpeg")):
        raise UserError("video format mp4 needs imageio and imageio-ffmpeg (pip install imageio-ffmpeg); "
                        "or use run.video_format=gif")


def _check_frames(frames: np.ndarray) -> np.ndarray:
    frames = np.asarray(frames)
    assert frames.ndim == 4 and frames.shape[-1] == 3 and frames.dtype == np.uint8, (
        f"frames must be uint8 [T, H, W, 3], got {frames.dtype} {frames.shape}"
    )
    return frames


def write_video(path: Path, frames: np.ndarray, fps: float, fmt: str = "gif") -> Path:
    """Write ``frames`` [T, H, W, 3] at ``fps`` frames per second; returns the path (suffix = format)."""
    check_format(fmt)
    frames = _check_frames(frames)
    path = Path(path).with_suffix(f".{fmt}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.{fmt}")
    if fmt == "gif":
        from PIL import Image

        images = [Image.fromarray(frame) for frame in frames]
        # GIF delays are in 10 ms units; a frame lasts round(1000 / fps) ms, at least 20 ms (browsers).
        duration = max(20, int(round(1000.0 / max(fps, 1e-3))))
        # Pillow stores identical consecutive frames once, with their delays summed; the comment lets
        # read_gif expand them back to one frame per step.
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0,
                       comment=f"{_FRAME_MS}{duration}")
    else:
        import imageio.v2 as imageio

        with imageio.get_writer(tmp, format="FFMPEG", fps=fps, macro_block_size=1) as writer:
            for frame in frames:
                writer.append_data(frame)
    tmp.replace(path)
    return path


def read_gif(path: Path) -> np.ndarray:
    """Decode a GIF back into frames [T, H, W, 3], one per step written (merged repeats expanded)."""
    from PIL import Image, ImageSequence

    frames = []
    with Image.open(path) as image:
        comment = image.info.get("comment", b"")
        text = comment.decode(errors="replace") if isinstance(comment, bytes) else str(comment)
        frame_ms = int(text[len(_FRAME_MS) :]) if text.startswith(_FRAME_MS) else None
        for frame in ImageSequence.Iterator(image):
            repeat = max(1, round(frame.info.get("duration", 0) / frame_ms)) if frame_ms else 1
            frames.extend([np.asarray(frame.convert("RGB"))] * repeat)
    return np.stack(frames)


def frame_grid(frames: np.ndarray, count: int = 16, columns: int = 8) -> np.ndarray:
    """``count`` evenly spaced frames tiled into one image [rows * H, columns * W, 3]."""
    frames = _check_frames(frames)
    pick = frames[np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)]
    columns = min(columns, len(pick))
    rows = -(-len(pick) // columns)
    height, width = frames.shape[1:3]
    grid = np.zeros((rows * height, columns * width, 3), np.uint8)
    for i, frame in enumerate(pick):
        r, c = divmod(i, columns)
        grid[r * height : (r + 1) * height, c * width : (c + 1) * width] = frame
    return grid


def log_video(writer: Any, tag: str, frames: np.ndarray, step: int, fps: float) -> str:
    """Add the video to TensorBoard: ``add_video`` with moviepy, else an image grid; returns which."""
    frames = _check_frames(frames)
    if _have("moviepy"):
        import torch

        video = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2)[None]
        writer.add_video(tag, video, step, fps=max(1, int(round(fps))))
        return "video"
    writer.add_image(f"{tag}_grid", frame_grid(frames), step, dataformats="HWC")
    return "grid"
