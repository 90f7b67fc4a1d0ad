"""Videos from matplotlib figures: MP4 (H.264, through imageio-ffmpeg's own ffmpeg, so no
system ffmpeg is needed) or GIF (imageio's Pillow writer), chosen by the file's suffix.

    with Video(path, fps=20) as video:
        for k in frames:
            draw(k)                    # update the artists of `fig`
            video.add(fig)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SUFFIXES = (".mp4", ".gif")


def check_path(path) -> Path:
    """A video path with a known suffix; ValueError naming it otherwise."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"a video must end in {' or '.join(SUFFIXES)}, got {str(path)!r}")
    return path


def frame(fig) -> np.ndarray:
    """The figure's pixels [H, W, 3] uint8, cropped to even sizes (H.264 needs them)."""
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    h, w = rgb.shape[0] // 2 * 2, rgb.shape[1] // 2 * 2
    return np.ascontiguousarray(rgb[:h, :w])


class Video:
    """Frames added one at a time, written to `path` (.mp4 or .gif) at `fps`."""

    def __init__(self, path, fps: int = 20):
        self.path, self.fps = check_path(path), fps
        self.frames = 0

    def __enter__(self) -> "Video":
        import imageio.v2 as imageio
        if self.path.suffix.lower() == ".mp4":
            self._writer = imageio.get_writer(self.path, format="FFMPEG", fps=self.fps,
                                              codec="libx264", quality=7, macro_block_size=1,
                                              pixelformat="yuv420p",
                                              ffmpeg_log_level="error")
        else:
            self._writer = imageio.get_writer(self.path, format="GIF", duration=1000 / self.fps,
                                              loop=0)
        return self

    def add(self, fig):
        self._writer.append_data(frame(fig))
        self.frames += 1

    def __exit__(self, kind, value, tb):
        self._writer.close()
        return False
