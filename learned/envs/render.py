"""Pictures of an episode: one frame of a world as an RGB array (matplotlib, off screen), and a GIF of frames.

A frame shows the walls (grey), the humans (blue discs of their radius, a line to their goal), the robots
(red discs, a cross on their goal) and, when the observation has them, the predicted paths of the people the
robot observes (thin orange lines, one per sample).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

DPI = 80
SIZE_IN = 6.0  # inches of the longer side


def draw(episodes, world: int = 0, predictions: np.ndarray | None = None) -> np.ndarray:
    """``[H, W, 3]`` uint8: world ``world`` of `learned.envs.episodes.Episodes` now."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle
    from shapely.plotting import plot_line, plot_polygon

    c = episodes.crowds
    x0, y0, x1, y1 = c.scenario.bounds
    w, h = x1 - x0, y1 - y0
    scale = SIZE_IN / max(w, h)
    fig = Figure(figsize=(max(w * scale, 2.0), max(h * scale, 2.0)), dpi=DPI)
    canvas = FigureCanvasAgg(fig)  # off screen, whatever backend pyplot has
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_axis_off()
    for geom in c.scenario.walls:
        if geom.geom_type.endswith("Polygon"):
            plot_polygon(geom, ax=ax, add_points=False, color="0.6")
        else:
            plot_line(geom, ax=ax, add_points=False, color="0.4", linewidth=2)
    rows = c.padded[world][c.present[world]]
    for r in rows:
        ax.add_patch(Circle(c.human_pos[r], c.human_radius[r], color="tab:blue", alpha=0.8))
        ax.plot(*np.stack([c.human_pos[r], c.human_goal[r]]).T, color="tab:blue", linewidth=0.5, alpha=0.3)
    for i in range(c.n_robots):
        ax.add_patch(Circle(c.robot_pos[world, i], c.robot_radius, color="tab:red"))
        ax.plot(*c.robot_goal[world, i], marker="x", color="tab:red", markersize=10)
        if predictions is not None:
            for track in predictions[i].reshape(-1, predictions.shape[-2], 2):
                if np.any(track):
                    ax.plot(*(track + c.robot_pos[world, i]).T, color="tab:orange", linewidth=0.6, alpha=0.5)
    ax.text(x0 + 0.02 * w, y1 - 0.05 * h, f"t = {c.time[world]:.2f} s", fontsize=10)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 4.0) -> Path:
    """Write ``frames`` (``[H, W, 3]`` uint8 each, as `draw` makes them) as an endlessly looping GIF."""
    from PIL import Image

    if not len(frames):
        raise ValueError("write_gif needs at least one frame")
    path = Path(path)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0,
                   optimize=True)
    return path
