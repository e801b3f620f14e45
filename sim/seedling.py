"""A procedural chili-pepper seedling at the two-leaf-one-heart stage, as triangle meshes.

One seedling: a hypocotyl (stem) rising from the substrate with a tilt and a slight bow, two
opposite lanceolate cotyledons (petiole, droop, curl, random yaw) at the crown, a heart bud on
top, and for older stock one or two small true leaves. All geometry is in the tray frame T,
metres; every part is a closed thin solid (sim.meshes). The shape is drawn from the
distributions of a WorldConfig with the caller's random generator, so it is a pure function of
that generator's state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim import meshes
from sim.world_config import WorldConfig

STEM_BURIED = 0.003
"""How far (m) the stem mesh continues below the substrate surface (the root collar)."""

LEAF_SAMPLES = (12, 5)
"""Grid of a leaf blade's upper surface: points along the midrib and across the blade."""


@dataclass(frozen=True)
class SeedlingPart:
    """One mesh of a seedling: kind (planning.world_model.PART_KINDS), name suffix such as
    "cotyledon0", vertices (N, 3) float64 m and faces (M, 3) int32 in the tray frame, rgba."""

    kind: str
    suffix: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Seedling:
    """A grown seedling, tray frame, metres / radians.

    stem_base: (3,) where the stem leaves the substrate; crown: (3,) top of the stem where the
    cotyledons attach; cotyledon_tips: (2, 3); leaf_axis: direction in [0, pi) of the line
    joining the cotyledon tips (xy); canopy_top_z: highest point; parts: the meshes.
    """

    stem_base: np.ndarray
    crown: np.ndarray
    stem_radius: float
    cotyledon_tips: np.ndarray
    leaf_axis: float
    canopy_top_z: float
    parts: tuple[SeedlingPart, ...]


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _vary(rng: np.random.Generator, rgba: tuple[float, ...], amount: float) -> tuple[float, ...]:
    """A colour with each RGB channel scaled by 1 + amount * N(0, 1), clipped to [0, 1]."""
    rgb = np.clip(np.array(rgba[:3]) * (1.0 + amount * rng.standard_normal(3)), 0.0, 1.0)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), float(rgba[3]))


def leaf_half_width(s: np.ndarray, width: float, petiole: float, petiole_half: float,
                    widest: float) -> np.ndarray:
    """Half-width (m) of a lanceolate leaf at the fractions s in [0, 1] of its length: a narrow
    petiole up to `petiole`, then a blade widest at the fraction `widest` of the blade, narrowing
    to a blunt point (never zero, so no triangle degenerates)."""
    sigma = np.clip((s - petiole) / (1.0 - petiole), 0.0, 1.0)
    a = widest / (1.0 - widest)  # sigma^a (1 - sigma) peaks at sigma = widest
    profile = sigma**a * (1.0 - sigma)
    profile /= widest**a * (1.0 - widest)
    return np.maximum(0.5 * width * profile, np.where(s < petiole, petiole_half, 1e-4))


def leaf_blade(start: np.ndarray, yaw: float, length: float, width: float, elevation: float,
               droop: float, curl: float, petiole: float, widest: float,
               thickness: float) -> tuple[meshes.Mesh, np.ndarray]:
    """A leaf as a thin solid, and its tip (3,), tray frame.

    start: attachment point; yaw: direction of the midrib in the tray xy plane (rad); length,
    width: m; elevation: midrib angle above horizontal at the base (rad); droop: how much that
    angle falls by the tip (rad, quadratic along the leaf); curl: rise of the blade edges above
    the midrib as a fraction of the half-width (negative: edges droop); petiole: fraction of the
    length that is petiole; widest: where on the blade it is widest (fraction)."""
    n_s, n_t = LEAF_SAMPLES
    s = np.linspace(0.0, 1.0, n_s)
    theta = elevation - droop * s**2
    ds = length / (n_s - 1)
    # Midrib by integrating the elevation angle (trapezoid rule keeps it smooth).
    th_mid = 0.5 * (theta[1:] + theta[:-1])
    x = np.concatenate([[0.0], np.cumsum(np.cos(th_mid) * ds)])
    z = np.concatenate([[0.0], np.cumsum(np.sin(th_mid) * ds)])
    hw = leaf_half_width(s, width, petiole, 0.0006, widest)
    t = np.linspace(-1.0, 1.0, n_t)
    local = np.empty((n_s, n_t, 3))
    local[..., 0] = x[:, None]
    local[..., 1] = t[None, :] * hw[:, None]
    local[..., 2] = z[:, None] + curl * hw[:, None] * t[None, :] ** 2
    c, sn = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    top = local @ R.T + start
    tip = np.array([x[-1], 0.0, z[-1]]) @ R.T + start
    return meshes.solidify(top, thickness), tip


def grow_seedling(rng: np.random.Generator, config: WorldConfig, stem_base: np.ndarray
                  ) -> Seedling:
    """Grow one seedling whose stem leaves the substrate at `stem_base` (3,), tray frame."""
    cfg = config
    height = _uniform(rng, cfg.stem_height_range)
    radius = 0.5 * _uniform(rng, cfg.stem_diameter_range)
    tilt = cfg.stem_tilt_max * float(rng.uniform()) ** cfg.stem_tilt_exponent
    tilt_dir = float(rng.uniform(0.0, 2.0 * math.pi))
    bow = _uniform(rng, (-cfg.stem_bow_max, cfg.stem_bow_max))
    lean = np.array([math.cos(tilt_dir), math.sin(tilt_dir), 0.0])
    side = np.array([-lean[1], lean[0], 0.0])
    crown = stem_base + height * (math.tan(tilt) * lean + np.array([0.0, 0.0, 1.0]))
    s = np.linspace(0.0, 1.0, 9)[:, None]
    stem_pts = stem_base + s * (crown - stem_base) + bow * np.sin(math.pi * s) * side
    stem_pts = np.concatenate([[stem_base - [0.0, 0.0, STEM_BURIED]], stem_pts])
    stem_r = radius * np.concatenate([[1.0], 1.0 - 0.15 * s[:, 0]])

    plant_colour = _vary(rng, cfg.leaf_rgba, cfg.colour_variation)
    parts = [
        SeedlingPart("stem", "stem", *meshes.tube(stem_pts, stem_r),
                     _vary(rng, cfg.stem_rgba, cfg.colour_variation)),
    ]

    yaw = float(rng.uniform(0.0, 2.0 * math.pi))
    length0 = _uniform(rng, cfg.cotyledon_length_range)
    width0 = _uniform(rng, cfg.cotyledon_width_range)
    top_r = stem_r[-1]
    tips = []
    for i in range(2):
        yaw_i = yaw + i * math.pi + float(rng.normal(0.0, cfg.cotyledon_opposite_jitter))
        direction = np.array([math.cos(yaw_i), math.sin(yaw_i), 0.0])
        mesh, tip = leaf_blade(
            start=crown + 0.8 * top_r * direction,
            yaw=yaw_i,
            length=length0 * float(rng.uniform(0.93, 1.07)),
            width=width0 * float(rng.uniform(0.93, 1.07)),
            elevation=_uniform(rng, cfg.cotyledon_elevation_range),
            droop=_uniform(rng, cfg.cotyledon_droop_range),
            curl=_uniform(rng, cfg.cotyledon_curl_range),
            petiole=_uniform(rng, cfg.cotyledon_petiole_range),
            widest=0.4,
            thickness=cfg.leaf_thickness,
        )
        tips.append(tip)
        parts.append(SeedlingPart("leaf", f"cotyledon{i}", *mesh,
                                  _vary(rng, plant_colour, 0.3 * cfg.colour_variation)))

    bud_r = 0.5 * _uniform(rng, cfg.bud_diameter_range)
    bud = meshes.ellipsoid(crown + [0.0, 0.0, 0.6 * bud_r], [bud_r, bud_r, 1.3 * bud_r])
    parts.append(SeedlingPart("leaf", "bud", *bud,
                              _vary(rng, cfg.bud_rgba, cfg.colour_variation)))

    if rng.uniform() < cfg.true_leaf_probability:
        count = 1 + int(rng.uniform() < 0.5)
        first = yaw + 0.5 * math.pi + float(rng.normal(0.0, 0.4))
        for i in range(count):
            yaw_i = first + i * math.pi + float(rng.normal(0.0, 0.3))
            length = _uniform(rng, cfg.true_leaf_length_range)
            mesh, _ = leaf_blade(
                start=crown + [0.0, 0.0, 1.2 * bud_r],
                yaw=yaw_i,
                length=length,
                width=length * _uniform(rng, cfg.true_leaf_width_ratio_range),
                elevation=_uniform(rng, cfg.true_leaf_elevation_range),
                droop=_uniform(rng, cfg.cotyledon_droop_range),
                curl=_uniform(rng, cfg.cotyledon_curl_range),
                petiole=0.3,
                widest=0.35,
                thickness=cfg.leaf_thickness,
            )
            parts.append(SeedlingPart("leaf", f"true_leaf{i}", *mesh,
                                      _vary(rng, plant_colour, 0.3 * cfg.colour_variation)))

    tips_arr = np.array(tips)
    d = tips_arr[1] - tips_arr[0]
    leaf_axis = math.atan2(d[1], d[0]) % math.pi
    canopy_top = max(float(p.vertices[:, 2].max()) for p in parts)
    return Seedling(
        stem_base=np.asarray(stem_base, dtype=float),
        crown=crown,
        stem_radius=radius,
        cotyledon_tips=tips_arr,
        leaf_axis=0.0 if leaf_axis >= math.pi else leaf_axis,
        canopy_top_z=canopy_top,
        parts=tuple(parts),
    )
