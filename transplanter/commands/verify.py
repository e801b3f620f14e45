"""`transplanter verify`: check grasps of a grown tray with the FCL verifier (planning.verifier).

Millimetres and degrees on the command line and in the output; the tray frame of
planning.frames (x along the columns, y along the rows, origin at the tray's centre).
"""

from __future__ import annotations

import math


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "verify",
        help="check a grasp (or every cell's oracle grasp) against the tray's FCL models",
        description="Grow a tray from a seed and check a grasp with the FCL grasp verifier: the "
        "vertical approach of both fingers, the closing stroke, the landing points in the cell "
        "and the palm above the canopy. By default the cell's oracle grasp is checked. The "
        "'depth' model verifies against obstacles seen in rendered depth images instead of "
        "the true meshes: by default two gantry-head captures centred over the fingers.",
    )
    p.add_argument("--tray-type", type=int, default=128,
                   help="cells per tray: 32, 50, 72, 128, 200 or 288 (default 128)")
    p.add_argument("--seed", type=int, default=0, help="tray seed (default 0)")
    p.add_argument("--cell", default=None, help="the cell as ROW,COL (0-based), e.g. 3,5")
    p.add_argument("--grasp", default=None,
                   help="tray-frame grasp X,Y,PHI,W in mm, mm, degrees, mm (default: the cell's "
                   "oracle grasp), e.g. --grasp -105,-34,159,18")
    p.add_argument("--all", action="store_true",
                   help="check the oracle grasp of every non-empty cell")
    p.add_argument("--model", choices=("truth", "depth"), default="truth",
                   help="world model: the true meshes, or obstacles seen in depth images")
    p.add_argument("--depth-source", choices=("head", "overhead"), default="head",
                   help="--model depth: two gantry-head captures per grasp, centred over the "
                   "fingers (default), or the tray camera's one overhead image")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(func=run)


def parse_cell(text: str) -> tuple[int, int]:
    """'R,C' -> (R, C); ValueError naming the expected form."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        r, c = (int(s) for s in parts)
    except ValueError:
        raise ValueError(f"--cell {text!r}: expected ROW,COL as two integers, e.g. 3,5") from None
    return r, c


def parse_grasp(text: str) -> tuple[float, float, float, float]:
    """'X,Y,PHI,W' in mm, mm, degrees, mm -> (x, y, phi, w) in m, m, rad, m."""
    parts = text.split(",")
    try:
        if len(parts) != 4:
            raise ValueError
        x, y, phi, w = (float(s) for s in parts)
    except ValueError:
        raise ValueError(f"--grasp {text!r}: expected X,Y,PHI,W as four numbers "
                         "(mm, mm, degrees, mm), e.g. 12.5,-3,90,14") from None
    if not all(math.isfinite(v) for v in (x, y, phi, w)):
        raise ValueError(f"--grasp {text!r}: every value must be finite")
    if w < 0.0:
        raise ValueError(f"--grasp {text!r}: the opening W must be >= 0 mm")
    return x * 1e-3, y * 1e-3, math.radians(phi), w * 1e-3


def _mm(value: float) -> float | None:
    return None if not math.isfinite(value) else round(value * 1e3, 3)


def verdict_record(verdict, clearance_range: float) -> dict:
    """One cell's verdict as plain JSON data: mm and degrees; a clearance at the verifier's
    range reads as that value ('at least'), null when the world has no part of that kind."""
    g = verdict.grasp
    return {
        "cell": list(verdict.cell),
        "ok": verdict.ok,
        "reasons": list(verdict.reasons),
        "clearance_mm": {k: _mm(v) for k, v in verdict.clearance.items()},
        "clearance_range_mm": _mm(clearance_range),
        "checks": dict(verdict.checks),
        "grasp": {"x_mm": _mm(g.x), "y_mm": _mm(g.y), "phi_deg": round(math.degrees(g.phi), 3),
                  "w_mm": _mm(g.w)},
    }


def _clearance_text(value: float, cap: float) -> str:
    if not math.isfinite(value):
        return "none"
    if value >= cap:
        return f">= {cap * 1e3:.1f} mm"
    return f"{value * 1e3:.2f} mm"


def run(args) -> int:
    from transplanter.cli import UsageError

    if args.all and (args.cell is not None or args.grasp is not None):
        raise UsageError("--all checks every cell's oracle grasp: leave out --cell and --grasp")
    if not args.all and args.cell is None:
        raise UsageError("give --cell ROW,COL (or --all)")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    cell = None if args.cell is None else parse_cell(args.cell)
    grasp = None if args.grasp is None else parse_grasp(args.grasp)

    import json

    from planning.verification import make_verifier
    from planning.verifier import VerifierConfig
    from sim.labels import oracle_grasp
    from sim.trays import TRAY_TYPES
    from sim.world import WorldConfig, grow_tray

    if args.tray_type not in TRAY_TYPES:
        raise UsageError(f"--tray-type {args.tray_type}: unknown tray type; use one of "
                         + ", ".join(map(str, TRAY_TYPES)))
    tray = grow_tray(WorldConfig(tray_type=args.tray_type), args.seed)
    truth = tray.world_model()
    if cell is not None:
        truth.cell(*cell)  # a cell outside the tray is a one-line error before any rendering
    obstacles = capture = camera_at = None
    if args.model == "depth":
        from sim.renderer import TrayRenderer

        renderer = TrayRenderer(tray)
        if args.depth_source == "head":
            from functools import partial

            from sim.camera import HeadCameraConfig, head_camera_model

            head = HeadCameraConfig()
            capture = partial(renderer.render_depth, config=head)
            camera_at = partial(head_camera_model, head)
        else:
            from planning.depth_model import depth_world_model

            image = renderer.render(depth=True, label=False)
            obstacles = depth_world_model(image.depth, image.camera, truth)
    verifier = make_verifier(args.model, truth, VerifierConfig(), depth_source=args.depth_source,
                             obstacles=obstacles, capture=capture, camera_at=camera_at,
                             soil_range=tray.config.substrate_depth_range)

    if args.all:
        grasps = {(c.row, c.col): oracle_grasp(tray, c.row, c.col) for c in truth.cells}
        grasps = {rc: g for rc, g in grasps.items() if g is not None}
    else:
        if grasp is None:
            grasp = oracle_grasp(tray, *cell)
            if grasp is None:
                raise UsageError(f"cell {cell[0]},{cell[1]} is empty: it has no oracle grasp; "
                                 "give one with --grasp X,Y,PHI,W")
        grasps = {cell: grasp}
    verdicts = {rc: verifier.verify(g, rc) for rc, g in grasps.items()}
    cap = verifier.config.clearance_range

    if args.json:
        print(json.dumps({
            "tray_type": args.tray_type,
            "seed": args.seed,
            "model": args.model,
            **({"depth_source": args.depth_source} if args.model == "depth" else {}),
            "cells": [verdict_record(v, cap) for v in verdicts.values()],
        }, indent=2))
        return 0

    for v in verdicts.values():
        g = v.grasp
        status = "ACCEPTED" if v.ok else "REJECTED"
        print(f"cell {v.cell[0]},{v.cell[1]} ({args.model} model): {status}  grasp x "
              f"{g.x * 1e3:.2f} mm, y {g.y * 1e3:.2f} mm, phi {math.degrees(g.phi):.1f} deg, "
              f"w {g.w * 1e3:.2f} mm")
        print("  clearance: " + ", ".join(
            f"{k} {_clearance_text(d, cap)}" for k, d in v.clearance.items()))
        if not args.all:
            print("  checks: " + ", ".join(
                f"{k} {'ok' if ok else 'FAILED'}" for k, ok in v.checks.items()))
        for reason in v.reasons:
            print(f"  - {reason}")
    if args.all:
        accepted = sum(v.ok for v in verdicts.values())
        print(f"{accepted} of {len(verdicts)} oracle grasps accepted "
              f"({len(truth.cells) - len(verdicts)} empty cells)")
    return 0
