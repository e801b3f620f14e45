"""The sweep's plots: pareto.png (speed against leaf clearance) and profile.png (one pick)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from planning.atomic import atomic_path
from transplanter.tuning.grid import SETTING_COLUMNS
from transplanter.tuning.recommendation import (
    COMMERCIAL_PICK_TIME_S,
    Recommendation,
    commercial_per_hour,
)


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the Pareto-optimal points of (N, 2) (both columns maximised), by column 0."""
    idx = []
    for i, p in enumerate(points):
        dominated = np.any(np.all(points >= p, axis=1) & np.any(points > p, axis=1))
        if not dominated:
            idx.append(i)
    return np.array(sorted(idx, key=lambda i: points[i, 0]), dtype=int)


def _short(r: Mapping[str, float], names: Sequence[str]) -> str:
    return " ".join(f"{1e3 * r[n]:g}" if n == "e_height" else f"{r[n]:g}" for n in names)


def plot_pareto(rows: Sequence[Mapping[str, float]], path: str | Path,
                rec: Recommendation | None = None,
                names: Sequence[str] = SETTING_COLUMNS, grippers: int = 1) -> None:
    """pareto.png: seedlings per hour against the minimum leaf clearance (mm), the Pareto front
    of the undamaging settings highlighted, damaging settings marked, the recommendation and the
    default ringed, each point labelled with its values of `names` (e_height in mm), the
    commercial mark of a head of `grippers` drawn; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if math.isfinite(r["min_clearance_mm"])]
    pts = np.array([[r["min_clearance_mm"], r["seedlings_per_hour"]] for r in rows]).reshape(-1, 2)
    damaged = np.array([r["damage_rate"] > 0 for r in rows], dtype=bool)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.scatter(pts[~damaged, 0], pts[~damaged, 1], c="tab:blue", label="no damage", zorder=3)
    if damaged.any():
        ax.scatter(pts[damaged, 0], pts[damaged, 1], c="tab:red", marker="x", s=60,
                   label="damaging", zorder=3)
    clean = np.flatnonzero(~damaged)
    if clean.size:
        front = clean[pareto_front(pts[clean])]
        ax.plot(pts[front, 0], pts[front, 1], "-o", c="tab:orange", mfc="none", ms=12,
                label="Pareto front (no damage)", zorder=2)
    for name, r, style in (("recommended", rec.best if rec else None, "*"),
                           ("default", rec.default if rec else None, "s")):
        if r is not None:
            ax.scatter([r["min_clearance_mm"]], [r["seedlings_per_hour"]], marker=style, s=220,
                       facecolors="none", edgecolors="k", label=name, zorder=4)
    # Settings often share a clearance (the grasps set it): alternate the labels' sides up
    # the plot so that neighbours do not print over each other.
    for n, i in enumerate(np.argsort(pts[:, 1], kind="stable")):
        side = 1 if n % 2 == 0 else -1
        ax.annotate(_short(rows[i], names), pts[i], fontsize=6, xytext=(6 * side, 0),
                    textcoords="offset points", ha="left" if side > 0 else "right",
                    va="center")
    each = "" if grippers == 1 else f" of each of {grippers} grippers"
    ax.axhline(commercial_per_hour(grippers), c="grey", ls=":",
               label=f"{COMMERCIAL_PICK_TIME_S:g} s per pick{each} (commercial)")
    if rec is not None:
        ax.axvline(1e3 * rec.limits[1], c="grey", ls="--", lw=0.8, label="clearance margin")
    ax.set_xlabel("minimum leaf clearance over the approach (mm, executed)")
    ax.set_ylabel("seedlings per hour (one head)" if grippers == 1 else
                  f"seedlings per hour (a head of {grippers} grippers)")
    units = ", ".join("e_height (mm)" if n == "e_height" else n for n in names)
    ax.set_title(f"approach settings: speed against clearance (labels: {units})", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def _shade_parts(profile: Mapping, axes) -> None:
    """Shade the parts of the cycle (part_names, part_s: in the order they run) on both axes
    and name each with its seconds at the foot of the top one."""
    if "part_s" not in profile:
        return
    t0 = 0.0
    for k, (name, dt) in enumerate(zip(profile["part_names"], profile["part_s"], strict=True)):
        if dt <= 0:
            continue
        for ax in axes:
            ax.axvspan(t0, t0 + dt, color=f"C{k}", alpha=0.12, lw=0)
        axes[0].annotate(f"{name}\n{dt:.2f} s", (t0 + 0.5 * dt, 0.02), fontsize=7,
                         xycoords=("data", "axes fraction"), ha="center", va="bottom")
        t0 += dt


def plot_profile(profile: Mapping, path: str | Path, title: str = "") -> None:
    """profile.png: executed TCP height (mm, world) and downward speed (m/s) over one pick, with
    point E, the canopy top and the substrate surface, and V1 and V2, marked, and the parts of
    the cycle shaded and timed (its breakdown); atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(profile["t"])
    fig, (az, av) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    az.plot(t, 1e3 * np.asarray(profile["z"]), c="k", label="TCP z (executed)")
    for key, label, style, at, ha, va in (
            ("z_e", "E (V1 -> V2)", "--", t[0], "left", "bottom"),
            ("canopy_top", "canopy top", ":", t[-1], "right", "top"),
            ("substrate", "substrate surface", "-.", t[-1], "right", "bottom")):
        az.axhline(1e3 * profile[key], ls=style, c="tab:blue", lw=1)
        az.annotate(label, (at, 1e3 * profile[key]), fontsize=8, ha=ha, va=va)
    az.set_ylabel("z (mm, world)")
    az.grid(alpha=0.3)
    az.legend(fontsize=8, loc="upper center")
    av.plot(t, -np.asarray(profile["vz"]), c="k", label="downward speed (executed)")
    for key, label in (("v1", "V1"), ("v2", "V2")):
        av.axhline(profile[key], ls="--", c="tab:red", lw=1)
        av.annotate(label, (t[-1], profile[key]), fontsize=8, ha="right", va="bottom")
    _shade_parts(profile, (az, av))
    av.set_xlabel("time from the pick's start (s)")
    av.set_ylabel("-vz (m/s)")
    av.grid(alpha=0.3)
    av.legend(fontsize=8, loc="upper center")
    if title:
        az.set_title(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
