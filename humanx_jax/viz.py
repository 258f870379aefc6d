"""Pictures and videos of skeletons (matplotlib + imageio; no display needed).

The physics issue adds MuJoCo offscreen rendering; this module draws the kinematic skeletons.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from humanx_jax.motion import atomic_write
from humanx_jax.skeleton import PARENTS

ACTOR_COLOUR = "#1f77b4"    # blue
REACTOR_COLOUR = "#d62728"  # red


def _setup_axes(ax, centre, radius, azim=-60.0):
    ax.set_xlim(centre[0] - radius, centre[0] + radius)
    ax.set_ylim(centre[1] - radius, centre[1] + radius)
    ax.set_zlim(0.0, 2.0)
    ax.set_box_aspect((1, 1, 2.0 / (2 * radius)))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.view_init(elev=15, azim=azim)


def _draw_person(ax, joints, colour, label=None):
    for j, p in enumerate(PARENTS):
        if p < 0:
            continue
        seg = joints[[p, j]]
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=colour, lw=2.5,
                label=label if j == 1 else None)
    ax.scatter(joints[15, 0], joints[15, 1], joints[15, 2], color=colour, s=60)


def render_frames(people, colours, labels=None, caption: str = "", size=(480, 480),
                  every: int = 1):
    """RGB frames of one or more skeleton sequences.

    people: list of (T, 22, 3) arrays (same T); colours: one matplotlib colour each.
    Returns (F, H, W, 3) uint8 with F = ceil(T / every).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    people = [np.asarray(p, np.float32) for p in people]
    allj = np.concatenate(people, axis=1)
    centre = np.median(allj[:, 0, :2], axis=0) if len(people) == 1 else \
        np.median(allj.reshape(-1, 3)[:, :2], axis=0)
    span = np.ptp(allj.reshape(-1, 3)[:, :2], axis=0).max()
    radius = max(1.2, 0.6 * span + 0.3)
    azim = -60.0
    if len(people) > 1:  # look from the side of the line between the first two people
        d = np.median(people[1][:, 0, :2] - people[0][:, 0, :2], axis=0)
        if np.linalg.norm(d) > 1e-3:
            azim = float(np.degrees(np.arctan2(d[1], d[0]))) - 90.0
    fig = plt.figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
    ax = fig.add_subplot(111, projection="3d")
    frames = []
    for t in range(0, people[0].shape[0], every):
        ax.cla()
        _setup_axes(ax, centre, radius, azim)
        for i, (p, c) in enumerate(zip(people, colours)):
            _draw_person(ax, p[t], c, labels[i] if labels else None)
        if labels:
            ax.legend(loc="upper right", fontsize=8)
        title = caption if len(caption) < 60 else caption[:57] + "..."
        ax.set_title(f"{title}\nframe {t}", fontsize=9)
        fig.canvas.draw()
        buf = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        frames.append(buf)
    plt.close(fig)
    return np.stack(frames)


def write_video(path, frames, fps: float = 30.0) -> Path:
    """Write (F, H, W, 3) uint8 frames as an mp4 (H.264 via imageio-ffmpeg), atomically."""
    import imageio.v2 as imageio

    def _write(tmp):
        with imageio.get_writer(tmp, fps=fps, codec="libx264", format="FFMPEG",
                                macro_block_size=8, quality=7) as w:
            for f in frames:
                w.append_data(f)

    return atomic_write(path, _write)


def interaction_video(path, actor, reactor, caption: str = "", fps: float = 30.0,
                      every: int = 1) -> Path:
    """Video of actor (blue) and reactor (red). actor, reactor: (T, 22, 3)."""
    frames = render_frames([actor, reactor], [ACTOR_COLOUR, REACTOR_COLOUR],
                           ["actor", "reactor"], caption, every=every)
    return write_video(path, frames, fps / every)
