"""A head's tray as a picture: its carriage's x over time, and its camera carriage's.

`write_timeline` draws, for a planned head of several grippers (transplanter.head_planner), the
world x of the head's carriage through every load (the loads alternately shaded, the head's
waits for its camera carriage in red) and, with a camera carriage (head.camera_carriage), the
carriage's x, its frames, and the nearest the head may come (head.carriage_gap), so that what
the carriage does while the head carries, places and comes back can be seen at a glance.
Written atomically as PNG. Seconds and metres.
"""

from __future__ import annotations

import os

import numpy as np

from planning.atomic import atomic_path
from planning.camera_carriage import FRAMES, frame_times

STEP = 0.01
"""Seconds between the samples drawn."""


def write_timeline(planner, path: str | os.PathLike, title: str = "") -> None:
    """The PNG at `path` of `planner`'s planned tray (a HeadPlanner after plan(); see the
    module docstring). ValueError when it planned no load."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    loads = planner.planned
    if not loads:
        raise ValueError("the head planned no load: there is no timeline to draw")
    q0 = loads[0].traj.start_q
    end = max(ld.t_start + ld.traj.duration for ld in loads)
    ts = np.arange(0.0, end + STEP, STEP)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    for k, ld in enumerate(loads):
        if k % 2:
            ax.axvspan(ld.t_start, ld.t_start + ld.traj.duration, color="0.93", lw=0)
        for seg in ld.traj.segments:
            if seg.name == "view_wait" and seg.duration > 0:
                ax.axvspan(ld.t_start + seg.t_start, ld.t_start + seg.t_end, color="tab:red",
                           alpha=0.25, lw=0)
    ax.plot(ts, planner.head_x(q0, ts), c="tab:blue", lw=1.2, label="head's carriage")
    car = planner.carriage
    if car is not None:
        x = car.x_at(ts)
        ax.plot(ts, x, c="tab:orange", lw=1.2, label="camera carriage")
        ax.plot(ts, x + car.side * planner.config.carriage_gap, c="tab:orange", lw=0.6,
                ls=":", label=f"nearest the head may come ({1e3 * planner.config.carriage_gap:.0f}"
                              f" mm)")
        shots = [r.t_start + f for r in car.runs for f in frame_times(r.traj, FRAMES)]
        ax.plot(shots, car.x_at(np.asarray(shots)), ".", c="tab:orange", ms=3,
                label="its frames")
    shots = [ld.t_start + f for ld in loads for f in frame_times(ld.traj, FRAMES)]
    if shots:
        ax.plot(shots, planner.head_x(q0, np.asarray(shots)), ".", c="tab:blue", ms=3,
                label="the head's own frames")
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Patch(color="tab:red", alpha=0.25, label="the head waits for the views"))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("carriage x (m, world)")
    ax.set_xlim(0.0, end)
    ax.set_title(title or f"{len(loads)} loads, {end:.1f} s")
    ax.legend(handles=handles, loc="upper right", fontsize=7, ncol=3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
