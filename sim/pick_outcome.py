"""What a pick leaves behind: the tray and the fingers after a lift, for each outcome of the pick.

A pick's outcome (sim.faults.FaultSampler.pick_outcome) is one of PICK_OUTCOMES:

* "held": the fingers lift the plug whole, with its substrate surface, stem and leaves; the
  cell is left empty (its walls show, and through its open bottom the table);
* "dropped": lifted as "held" (the cell is the same), then lost during the carry before the
  place, so the fingers reach the destination empty;
* "slipped": the grip slips, the plug stays in its cell as it stood and the fingers lift empty;
* "broken": the plug breaks: the seedling rises with the upper part of its plug, the lower
  REMNANT_FRACTION of it stays in the cell as a remnant whose flat top is the cell's new soil.

`after_lift` gives both sides of it as plain data, tray frame T, metres: the tray's WorldModel
after the lift (what the head camera sees over the cell; `around` keeps what stands near it)
and the parts the fingers hold as they leave the cell (what the gripper camera sees under
them, once moved with the fingers).
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from planning.world_model import MeshPart, WorldModel
from sim import meshes

PICK_OUTCOMES = ("held", "slipped", "dropped", "broken")
"""What a pick attempt does (the module docstring)."""

LIFTED_KINDS = ("plug", "substrate", "stem", "leaf")
"""The part kinds of a cell that leave it with a lifted plug: the plug with its top surface and
the seedling (the walls are the tray's)."""

REMNANT_FRACTION = 0.4
"""The part of a broken plug's height (its bottom to its soil surface) that stays in the cell.
The blades hold a plug from its surface down to their tips, 25 mm into a 128-cell plug 40 mm
tall; below them only the roots hold it together, and that is where a plug tears: the lower
15 mm (0.375) there, rounded up."""


class Lift(NamedTuple):
    """Both sides of a lift: the tray after it and the parts the fingers hold (tray frame, at
    the pose they had in the cell: move them with the fingers' rise and travel)."""

    world: WorldModel
    lifted: tuple[MeshPart, ...]


def split_frustum(part: MeshPart, z: float) -> tuple[MeshPart, MeshPart]:
    """A solid made by sim.meshes.frustum (its vertices: the bottom loop, then the top loop,
    each at one height) cut by the horizontal plane at height z (m, strictly between them):
    (the part below, the part above), both closed solids named as `part`."""
    v = np.asarray(part.vertices, dtype=float)
    k = len(v) // 2
    bottom, top = v[:k], v[k:]
    z0, z1 = bottom[:, 2], top[:, 2]
    if len(v) != 2 * k or np.ptp(z0) > 1e-12 or np.ptp(z1) > 1e-12 or z0[0] >= z1[0]:
        raise ValueError(f"{part.name}: not a frustum of a bottom and a top loop")
    if not z0[0] < z < z1[0]:
        raise ValueError(f"{part.name}: cut height {z:.4f} m must lie strictly between its "
                         f"bottom {z0[0]:.4f} m and top {z1[0]:.4f} m")
    s = (z - z0[0]) / (z1[0] - z0[0])
    mid = bottom + s * (top - bottom)
    below, above = meshes.frustum(bottom, mid), meshes.frustum(mid, top)
    return (replace(part, vertices=below[0], faces=below[1]),
            replace(part, vertices=above[0], faces=above[1]))


def after_lift(world: WorldModel, cell: tuple[int, int], outcome: str) -> Lift:
    """The tray `world` (its true WorldModel, tray frame) after the lift of `cell` (row, col)
    with `outcome` (one of PICK_OUTCOMES), and what the fingers hold as they leave the cell.

    "held" and "dropped": the cell's plug, substrate surface, stem and leaves are lifted; its
    CellGeometry has no plant and its soil at its bottom (-depth). "slipped": the world as it
    is, nothing lifted. "broken": the plug is cut REMNANT_FRACTION of its height above its
    bottom; its lower part stays ("<plug name>/remnant", the cell's soil at its top) and its
    upper part is lifted with the surface and the seedling. Every other part keeps its place
    and order."""
    if outcome not in PICK_OUTCOMES:
        raise ValueError(f"pick outcome {outcome!r} is not one of {', '.join(PICK_OUTCOMES)}")
    target = world.cell(*cell)
    key = (target.row, target.col)
    if outcome == "slipped":
        return Lift(world, ())
    lifted, stays = [], []
    soil = -target.depth
    for p in world.parts:
        if p.cell is None or tuple(p.cell) != key or p.kind not in LIFTED_KINDS:
            stays.append(p)
        elif outcome == "broken" and p.kind == "plug":
            z = p.vertices[:, 2]
            soil = float(z.min() + REMNANT_FRACTION * (z.max() - z.min()))
            remnant, upper = split_frustum(p, soil)
            stays.append(replace(remnant, name=f"{p.name}/remnant"))
            lifted.append(upper)
        else:
            lifted.append(p)
    emptied = replace(target, substrate_z=soil, stem_base=None, leaf_axis=None,
                      canopy_top_z=None)
    cells = tuple(emptied if (c.row, c.col) == key else c for c in world.cells)
    return Lift(replace(world, cells=cells, parts=tuple(stays)), tuple(lifted))


def around(world: WorldModel, cell: tuple[int, int], reach: int = 1) -> WorldModel:
    """`world` with only the parts of the cells within `reach` rows and columns of `cell` (row,
    col) and the parts of no cell: all a head-camera view over the cell can show (the view is
    13-15 mm across, and leaves reach 5-20 mm into the next cells, never two cells on), and
    cheap to render: sim.renderer.TrayRenderer registers a world's parts anew whenever the
    index of a leaf in it changes, as it does for every part after a lifted cell's."""
    r0, c0 = (int(v) for v in cell)
    world.cell(r0, c0)  # a cell outside the tray is an error here
    near = tuple(p for p in world.parts if p.cell is None
                 or max(abs(p.cell[0] - r0), abs(p.cell[1] - c0)) <= reach)
    return replace(world, parts=near)
