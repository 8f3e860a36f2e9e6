"""Render navigation episodes with matplotlib: a PNG of the paths, an MP4 of the motion.

MP4 frames are drawn with matplotlib's Agg canvas and encoded with PyAV (libx264), which the
environment already has through LeRobot; no ffmpeg binary is needed.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mimicd.data.schema import Scene

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _axes(scene: Scene, ax):
    for o in scene.obstacles:
        ax.add_patch(plt.Circle((o.cx, o.cy), o.r, color="0.8", zorder=0))
    if scene.xlim:
        ax.set_xlim(*scene.xlim)
    if scene.ylim:
        ax.set_ylim(*scene.ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def render_png(paths: np.ndarray, scene: Scene, path: str | Path, title: str = "") -> Path:
    """Draw one episode's paths ``[N, T, 2]`` (start dot, end cross) into a PNG."""
    paths = np.asarray(paths)
    fig, ax = plt.subplots(figsize=(8, 5))
    _axes(scene, ax)
    for k, p in enumerate(paths):
        c = COLORS[k % len(COLORS)]
        ax.plot(p[:, 0], p[:, 1], color=c, label=f"agent_{k}")
        ax.plot(*p[0], "o", color=c)
        ax.plot(*p[-1], "x", color=c)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


def render_mp4(paths: np.ndarray, scene: Scene, path: str | Path, fps: int = 10) -> Path:
    """Animate one episode's paths ``[N, T, 2]`` into an H.264 MP4."""
    paths = np.asarray(paths)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    _axes(scene, ax)
    trails = [ax.plot([], [], color=COLORS[k % len(COLORS)])[0] for k in range(len(paths))]
    dots = [ax.plot([], [], "o", color=COLORS[k % len(COLORS)])[0] for k in range(len(paths))]

    def frames():
        for t in range(paths.shape[1]):
            for k, p in enumerate(paths):
                trails[k].set_data(p[: t + 1, 0], p[: t + 1, 1])
                dots[k].set_data([p[t, 0]], [p[t, 1]])
            fig.canvas.draw()
            yield np.asarray(fig.canvas.buffer_rgba())[..., :3]

    try:
        return write_mp4(frames(), path, fps)
    finally:
        plt.close(fig)


def write_mp4(frames, path: str | Path, fps: float) -> Path:
    """Encode RGB frames (``[H, W, 3]`` uint8 each) into an H.264 MP4 with PyAV (odd sizes are
    cropped to even ones, as yuv420p needs)."""
    import av

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        stream.pix_fmt = "yuv420p"
        for i, frame in enumerate(frames):
            frame = np.ascontiguousarray(frame)
            h, w = frame.shape[0] // 2 * 2, frame.shape[1] // 2 * 2
            if i == 0:
                stream.width, stream.height = w, h
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame[:h, :w], format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def render_overlay(trajs: np.ndarray, scene: Scene, path: str | Path, title: str = "") -> Path:
    """Every episode's paths ``(E, N, T, 2)`` overlaid, one colour per agent (the paper's
    trajectory figures)."""
    trajs = np.asarray(trajs)
    e, n = trajs.shape[:2]
    gaps = np.full((n, e, 1, 2), np.nan)  # separate the episodes' polylines
    joined = np.concatenate([trajs.transpose(1, 0, 2, 3), gaps], axis=2).reshape(n, -1, 2)
    return render_png(joined, scene, path, title=title)
