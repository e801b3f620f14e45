"""The recommendation: the fastest setting that does no harm, compared with the default.

Admissible: zero damage, an entry speed at most a limit (m/s), a least executed leaf clearance
at least a margin (m), and a success rate no lower than the default setting's.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from planning.pick import PickContract
from transplanter.tuning.grid import SETTING_COLUMNS, setting_key, setting_label

COMMERCIAL_PICK_TIME_S = 2.5
"""Time per pick of one gripper of the fastest commercial lines (Visser Pic-O-Mat: 35,000
plants/h with 24 grippers)."""

def commercial_per_hour(grippers: int = 1) -> float:
    """The commercial mark of a head of `grippers` (seedlings per hour): COMMERCIAL_PICK_TIME_S
    a pick for each of its grippers."""
    return grippers * 3600.0 / COMMERCIAL_PICK_TIME_S


DEFAULT_MAX_ENTRY_SPEED = 0.1
"""Default limit (m/s) of the finger speed entering the substrate: the default slow speed V2
(MotionConfig.v2). The slow approach exists so the blades part the
loose peat of the plug rather than ram it (a fast blade compacts and cracks the plug and jolts
the root ball); the limit is an engineering guard against the gantry still moving at its fast
speed at the surface, configurable (--max-entry-speed), not a measured property of the
substrate."""

DEFAULT_MIN_CLEARANCE_MARGIN = PickContract().leaf_clearance
"""Default least executed leaf clearance (m) of a recommended setting: the verifier's own
(planning.pick.PickContract.leaf_clearance, 0.5 mm), so that a setting buys no speed with the
tracking error of a faster motion eating into the clearance every approach was verified with
(`transplanter tune` takes the base scenario's)."""

SPEED_TOL = 1e-6
"""m/s: an entry speed this close above the limit meets it (a V2 equal to the limit is executed
within about 1e-9 m/s of it)."""


@dataclass(frozen=True)
class Recommendation:
    """The fastest admissible setting (None when none is) and the default's row; rejected:
    {reason: how many settings}; limits: (max entry speed m/s, min clearance m, min success)."""

    best: dict[str, float] | None
    default: dict[str, float] | None
    rejected: dict[str, int]
    limits: tuple[float, float, float]


def recommend(rows: Iterable[Mapping[str, float]], *,
              max_entry_speed: float = DEFAULT_MAX_ENTRY_SPEED,
              min_clearance_margin: float = DEFAULT_MIN_CLEARANCE_MARGIN,
              default_key: tuple[float, ...] | None = None) -> Recommendation:
    """The fastest (most seedlings per hour) setting with zero damage, an entry speed at most
    max_entry_speed (m/s), a minimum leaf clearance at least min_clearance_margin (m) and a
    success rate no lower than the default's (the row with setting_key == default_key, when
    present); ties go to the larger clearance, then the slower entry."""
    rows = [dict(r) for r in rows]
    default = next((r for r in rows if default_key is not None
                    and setting_key(r) == default_key), None)
    min_success = default["success_rate"] if default is not None else 0.0
    rejected: dict[str, int] = {}
    ok = []
    for r in rows:
        reasons = []
        if not r["damage_rate"] == 0.0:
            reasons.append("damage")
        if not r["entry_speed_m_s"] <= max_entry_speed + SPEED_TOL:
            reasons.append(f"entry speed above {max_entry_speed:g} m/s")
        if not r["min_clearance_mm"] >= 1e3 * min_clearance_margin - 1e-9:
            reasons.append(f"leaf clearance below {1e3 * min_clearance_margin:g} mm")
        if not r["success_rate"] >= min_success - 1e-12:
            reasons.append("lower success rate than the default")
        for reason in reasons:
            rejected[reason] = rejected.get(reason, 0) + 1
        if not reasons:
            ok.append(r)
    best = max(ok, key=lambda r: (r["seedlings_per_hour"], r["min_clearance_mm"],
                                  -r["entry_speed_m_s"]), default=None)
    return Recommendation(best, default, rejected,
                          (max_entry_speed, min_clearance_margin, min_success))


def _describe(r: Mapping[str, float], names: Sequence[str]) -> str:
    return (f"{setting_label({n: r[n] for n in names})}: {r['seedlings_per_hour']:.0f} "
            f"seedlings/h ({r['cycle_time_s']:.2f} s per pick), leaf clearance "
            f"{r['min_clearance_mm']:.2f} mm, entry {r['entry_speed_m_s']:.3f} m/s, lateral "
            f"{r['max_lateral_mm']:.3f} mm, damage {100 * r['damage_rate']:.1f} %, success "
            f"{100 * r['success_rate']:.1f} %")


def recommendation_text(rec: Recommendation, names: Sequence[str] = SETTING_COLUMNS,
                        grippers: int = 1) -> str:
    """The printed recommendation: the chosen setting vs the default and vs 2.5 s per pick of
    each of the head's `grippers`."""
    speed, margin, success = rec.limits
    names = list(SETTING_COLUMNS) + [n for n in names if n not in SETTING_COLUMNS]
    lines = [f"criteria: zero damage, entry speed <= {speed:g} m/s, leaf clearance >= "
             f"{1e3 * margin:g} mm, success rate >= {100 * success:.1f} % (the default's)"]
    commercial = commercial_per_hour()
    if rec.best is None:
        why = ", ".join(f"{k}: {v}" for k, v in sorted(rec.rejected.items()))
        lines.append(f"no setting meets them ({why})")
    else:
        lines.append("recommended  " + _describe(rec.best, names))
    if rec.default is not None:
        lines.append("default      " + _describe(rec.default, names))
        if rec.best is not None and rec.default["seedlings_per_hour"] > 0:
            gain = rec.best["seedlings_per_hour"] / rec.default["seedlings_per_hour"] - 1.0
            lines.append(f"  {100 * gain:+.0f} % seedlings per hour over the default")
    if rec.best is not None:
        ratio = rec.best["seedlings_per_hour"] / (grippers * commercial)
        head = "" if grippers == 1 else f", {grippers * commercial:.0f} for {grippers} grippers"
        lines.append(f"commercial   {COMMERCIAL_PICK_TIME_S:g} s per pick = {commercial:.0f} "
                     f"seedlings/h per gripper{head}: the recommended setting reaches "
                     f"{ratio:.2f} x")
    return "\n".join(lines)
