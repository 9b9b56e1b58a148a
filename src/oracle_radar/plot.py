"""Top-down pictures of a deployment: room, radars with their fields of view, ground truth
and tracks (matplotlib, no display needed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle, Wedge

from oracle_radar.io.tables import TrackTable
from oracle_radar.models.pose import Pose2D

RADAR_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def draw_radars(
    ax,
    poses: Mapping[str, Pose2D],
    fov_deg: float = 60.0,
    range_m: float = 7.0,
    colors: Sequence[str] = RADAR_COLORS,
) -> None:
    for k, (name, p) in enumerate(poses.items()):
        col = colors[k % len(colors)]
        boresight_deg = 90.0 + p.theta_deg  # +y of the radar, as an angle from world +x
        ax.add_patch(
            Wedge(
                (p.x_m, p.y_m),
                range_m,
                boresight_deg - fov_deg,
                boresight_deg + fov_deg,
                alpha=0.06,
                color=col,
                lw=0,
            )
        )
        ax.plot(p.x_m, p.y_m, marker="s", color=col, ms=8, mec="k")
        d = np.array([-np.sin(p.theta_rad), np.cos(p.theta_rad)]) * 0.5
        ax.annotate(
            "",
            (p.x_m + d[0], p.y_m + d[1]),
            (p.x_m, p.y_m),
            arrowprops={"arrowstyle": "->", "color": col, "lw": 1.5},
        )
        ax.text(p.x_m, p.y_m - 0.25, name, ha="center", va="top", fontsize=8)


def _room_axes(ax, room_wh, poses, truth, title):
    if room_wh is not None:
        ax.add_patch(Rectangle((0, 0), room_wh[0], room_wh[1], fill=False, lw=2, color="k"))
    draw_radars(ax, poses)
    if truth is not None and len(truth):
        for pid in np.unique(truth.ids):
            m = truth.ids == pid
            ax.plot(
                truth.xy[m, 0],
                truth.xy[m, 1],
                color="k",
                lw=2.5,
                alpha=0.3,
                label="truth" if pid == truth.ids.min() else None,
            )
    ax.set_aspect("equal")
    if room_wh is not None:
        ax.set_xlim(-1.0, room_wh[0] + 1.0)
        ax.set_ylim(-1.0, room_wh[1] + 1.0)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)


def plot_scene(
    path: str | Path,
    *,
    room_wh: tuple[float, float] | None,
    poses: Mapping[str, Pose2D],
    truth: TrackTable | None = None,
    tracks: Mapping[str, TrackTable] | None = None,
    title: str = "",
    fused: TrackTable | None = None,
    fused_title: str = "",
) -> Path:
    """Write a PNG: the room, radars and FoV wedges, truth paths and each radar's tracks (in
    the world frame); with ``fused``, a second panel with the fused tracks, one colour per
    central track id."""
    n = 2 if fused is not None else 1
    fig, axes = plt.subplots(1, n, figsize=(7.5 * n, 5.2), dpi=110, squeeze=False)
    ax = axes[0, 0]
    _room_axes(ax, room_wh, poses, truth, title)
    for k, (name, tt) in enumerate((tracks or {}).items()):
        if len(tt):
            ax.scatter(
                tt.xy[:, 0],
                tt.xy[:, 1],
                s=3,
                color=RADAR_COLORS[k % len(RADAR_COLORS)],
                alpha=0.5,
                label=f"{name} tracks",
            )
    ax.legend(loc="upper right", fontsize=7, markerscale=3)
    if fused is not None:
        ax = axes[0, 1]
        _room_axes(ax, room_wh, poses, truth, fused_title)
        cmap = plt.get_cmap("tab20")
        for k, tid in enumerate(np.unique(fused.ids)):
            m = fused.ids == tid
            ax.plot(fused.xy[m, 0], fused.xy[m, 1], ".", ms=2.5, color=cmap(k % 20))
        ax.plot([], [], ".", color="tab:blue", label="fused tracks (colour = id)")
        ax.legend(loc="upper right", fontsize=7, markerscale=3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
