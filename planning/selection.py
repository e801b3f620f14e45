"""Grasp selection: the first verified, reachable grasp of a cell, from its ranked candidates.

`GraspSelector.select(cell, candidates, plan)` tries the candidates in rank order. Each is
checked by the verifier (planning.verification.Verifier); right after one is rejected, up to
refine.count refinements of it (planning.placement.GraspRefiner: the nearest finger placements
whose blades miss every leaf and stem of the verifier's own model) are checked in turn. The
first accepted grasp that `plan` can plan is chosen (it returns Unplannable, or
planning.motion's ValueError, for one it cannot); a cell left without one is refined
once more, a little wider (refine.retry_shift). Nothing unverified is chosen, unless there is
no verifier at all (verification off: the candidates in rank order). Tray frame T; metres and
radians.

Given the tray camera's survey (planning.depth_model.survey_model: the surfaces seen from
above), the candidates it already rules out are not verified (a head-camera verifier takes no
views for them), and refiners see beyond the verifier's views: see GraspSelector.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Generic, TypeVar

from planning.grasp import TrayGrasp
from planning.placement import GraspRefiner, RefineConfig
from planning.verification import Verifier
from planning.verifier import Verdict
from planning.world_model import CellGeometry, MeshPart, WorldModel

SKIP_KINDS = ("perceived empty", "no candidate", "not verified", "unreachable", "tray stopped")
"""Why a cell gets no grasp: perception called it empty; it gave no candidate; no candidate
passed the verifier; every verified candidate was out of the gantry's reach (`plan` failed);
registration stopped the tray before its first pick (transplanter.tray_planner)."""

P = TypeVar("P")


@dataclass(frozen=True)
class Unplannable:
    """What a selection's `plan` returns for an accepted grasp it cannot plan: why (one line,
    e.g. that no destination cell takes the plant)."""

    reason: str


@dataclass(frozen=True)
class Selection(Generic[P]):
    """The outcome of one cell. grasp: the chosen tray-frame grasp, None when the cell is
    skipped; verdict: its Verdict (None: unverified, no verifier); plan: what `plan` returned
    for it; tried: grasps checked (candidates and refinements, verified or screened out by the
    survey); refined: the grasp is a refinement of a rejected candidate; reason: why no grasp
    was chosen (one line); skip: one of SKIP_KINDS when no grasp was chosen."""

    grasp: TrayGrasp | None = None
    verdict: Verdict | None = None
    plan: P | None = None
    tried: int = 0
    refined: bool = False
    reason: str | None = None
    skip: str | None = None


def screened(grasp: Sequence[float], cell: tuple[int, int]) -> Verdict:
    """The rejection of a candidate that the survey shows meeting a leaf or stem (not
    verified: no view was taken for it)."""
    return Verdict(False, ["screen: a blade meets a surface the tray camera's survey shows"],
                   {}, {}, TrayGrasp(*grasp), cell)


def unfit(grasp: Sequence[float], cell: tuple[int, int], why: str) -> Verdict:
    """The rejection of a grasp the machine cannot take where it stands (select's `fits`),
    before any verification (no view was taken for it)."""
    return Verdict(False, [f"fit: {why}"], {}, {}, TrayGrasp(*grasp), cell)


class GraspSelector:
    """The selection policy of one tray (see the module docstring).

    verifier: the tray's verifier, None with verification off; refine: whether and how far
    rejected candidates are refined; survey: the tray camera's survey, or None; world: the tray
    model grasps are planned on without a verifier (with one: the model each was checked on).

    Refiners hold the blades to the verifier's config (GraspRefiner.for_verifier). A verifier
    that checks every grasp on its `world` gets one refiner of that world, its triangles
    gathered once. For one that checks each grasp on a model made for it (`grasp_model`), each
    rejected candidate's refiner starts from that candidate's model, and sees the model of each
    refinement it proposes before it proposes the next (not those of other candidates: each
    model is conservative about what its own views hide, and another view's hidden regions
    would block what this one sees).

    With a survey, each candidate is first screened on it: one whose blades meet a surface the
    survey shows over the cell, held to refine.survey_slack less clearance than the verifier
    (the survey may place an edge a grid step outward), is rejected without being verified
    ("screen: ...") and refined on the survey alone; another is verified and, if rejected,
    refined on the survey and the candidate's own model. The last retry then proposes on the
    survey, asking refine.retry_slack less clearance (a screened candidate clear at that slack
    is verified first); without a survey it proposes on the verifier's `world`, and is left out
    when the verifier models each grasp on its own (no refiner knows the whole cell). With
    refinement off every candidate is verified and none is refined. No refinement is verified
    twice in a cell."""

    def __init__(self, verifier: Verifier | None, refine: RefineConfig,
                 survey: WorldModel | None = None, world: WorldModel | None = None) -> None:
        if verifier is None and world is None:
            raise ValueError("GraspSelector: without a verifier, give the world to plan on")
        self.verifier = verifier
        self.refine = refine
        self.survey = survey
        self.world = world
        self._whole: GraspRefiner | None = None

    def select(self, cell: tuple[int, int], candidates: Sequence[Sequence[float]],
               plan: Callable[[TrayGrasp, CellGeometry, Verdict | None], P | Unplannable],
               perceived_empty: bool = False, max_tries: int = 0,
               fits: Callable[[TrayGrasp], str | None] | None = None) -> Selection[P]:
        """The Selection of cell (row, col) from its ranked tray-frame candidates (x, y m, phi
        rad, w m): the first grasp tried (see the class docstring) that the verifier accepts
        and that plan(grasp, cell geometry, verdict) plans (the geometry the grasp was checked
        on: soil level and canopy top as the verifier knows them; the verdict None without a
        verifier): it returns an Unplannable, or raises the motion's ValueError, for one it
        cannot. A cell perceived empty gets none; max_tries > 0: none after that many grasps
        tried (no later one is verified). fits(grasp): why the machine cannot take a grasp
        where it stands, from its geometry alone (None: it can), asked before the verifier (no
        view taken for a grasp it refuses, nor is one refined from it; such a grasp counts as
        tried but not toward max_tries)."""
        if perceived_empty:
            return Selection(reason="perceived empty", skip="perceived empty")
        if not candidates:
            return Selection(reason="no candidate", skip="no candidate")
        first_reason, verified, n, counted = None, 0, 0, 0
        attempts = self.attempts(cell, candidates, fits)
        # The limit is checked before the next attempt is drawn: drawing it verifies it.
        while not (max_tries and counted >= max_tries):
            cand, verdict, refined = next(attempts, (None, None, None))
            if cand is None:
                break
            n += 1
            counted += not (verdict is not None and verdict.reasons
                            and verdict.reasons[0].startswith("fit: "))
            if verdict is not None:
                if not verdict.ok:
                    first_reason = first_reason or verdict.reasons[0]
                    continue
                cand = verdict.grasp
            verified += 1
            grasp = TrayGrasp(*cand)
            try:
                planned = plan(grasp, self.checked_cell(grasp, cell), verdict)
            except ValueError as e:  # the motion planner's refusal (out of reach)
                first_reason = first_reason or f"motion: {e}"
                continue
            if isinstance(planned, Unplannable):
                first_reason = first_reason or f"motion: {planned.reason}"
                continue
            return Selection(grasp, verdict, planned, n, refined)
        what = "verified, reachable" if self.verifier is not None else "reachable"
        within = f" in {n} tries (max_tries)" if max_tries and counted == max_tries else ""
        # A grasp `fits` refused may suit the machine standing elsewhere: as one verified.
        return Selection(tried=n, reason=f"no {what} candidate of {len(candidates)}{within}: "
                                         f"{first_reason}",
                         skip="unreachable" if verified or n > counted else "not verified")

    def checked_cell(self, grasp: Sequence[float], cell: tuple[int, int]) -> CellGeometry:
        """The geometry of cell (row, col) in the model the grasp was checked on (its own model
        or the verifier's world; `world` without a verifier)."""
        if self.verifier is None:
            return self.world.cell(*cell)
        model = self.verifier.grasp_model(grasp, cell)
        return (self.verifier.world if model is None else model).cell(*cell)

    def plant_parts(self, grasp: Sequence[float], cell: tuple[int, int]) -> list[MeshPart]:
        """The leaf and stem surfaces of the seedling of cell (row, col) as the machine knows them
        when `grasp` is chosen (what a place check keeps clear of once it is released): those of
        the cell in the tray camera's survey where there is one, else in the model the grasp was
        checked on (the world without a verifier); a head-depth model's stand-ins for what its
        views did not see are left out. Exact for the truth; a survey files each surface under
        the cell below it, so it misses the plant's leaves beyond its cell and keeps a
        neighbour's over it (a wider net would carry neighbours' leaves into the destination
        as this plant's, and the place checks would then refuse its free cells)."""
        if self.survey is not None:
            model = self.survey
        elif self.verifier is None:
            model = self.world
        else:
            model = self.verifier.grasp_model(grasp, cell) or self.verifier.world
        return [p for p in model.parts
                if p.kind in ("leaf", "stem") and p.cell is not None
                and tuple(p.cell) == tuple(cell) and "/unseen/" not in p.name
                and "collar" not in p.name]

    def whole_refiner(self) -> GraspRefiner:
        """The refiner of the verifier's `world`, made once."""
        if self._whole is None:
            self._whole = GraspRefiner.for_verifier(self.verifier.world, self.verifier.config,
                                                    self.refine, self.verifier.gripper)
        return self._whole

    def attempts(self, rc: tuple[int, int], candidates: Sequence[Sequence[float]],
                 fits: Callable[[TrayGrasp], str | None] | None = None
                 ) -> Iterator[tuple[Sequence[float], Verdict | None, bool]]:
        """(grasp, Verdict or None, refined) for the grasps of cell rc in the order they are tried
        (the class docstring), from its ranked candidates, those `fits` refuses (select) with
        their `unfit` Verdict; `select` stops at the first it chooses."""
        verifier, refine = self.verifier, self.refine

        def refused(grasp) -> Verdict | None:
            why = None if fits is None else fits(TrayGrasp(*grasp))
            return None if why is None else unfit(grasp, rc, why)

        if verifier is None:
            for cand in candidates:
                yield cand, refused(cand), False
            return

        around = screen = None
        if self.survey is not None and refine.enabled:
            # A blade that fits the cell lies over the cell's own section, so the refiner needs
            # only the surfaces seen over the cell (survey parts go by the cell under them).
            around = replace(self.survey,
                             parts=tuple(p for p in self.survey.parts if p.cell == rc))
            screen = GraspRefiner.for_verifier(around, verifier.config, refine,
                                               verifier.gripper, slack=refine.survey_slack)
        own_models = False  # some grasp of this cell was checked on a model made for it
        tried: list[TrayGrasp] = []  # refinements verified in this cell
        for cand in candidates:
            if (no := refused(cand)) is not None:
                yield cand, no, False
                continue
            if screen is not None and not screen.clear(cand):
                yield cand, screened(cand, rc), False
                refiner = copy.copy(screen)  # see() rebinds its arrays: the screen keeps its own
            else:
                verdict = verifier.verify(cand, rc)
                yield cand, verdict, False
                if not refine.enabled:
                    continue
                model = verifier.grasp_model(cand, rc)
                own_models |= model is not None
                if verdict.ok:
                    continue
                if screen is not None:
                    refiner = copy.copy(screen)
                    if model is not None:
                        refiner.see(model)
                elif model is not None:
                    refiner = GraspRefiner.for_verifier(model, verifier.config, refine,
                                                        verifier.gripper)
                else:
                    refiner = self.whole_refiner()
            yield from self._refinements(refiner, cand, rc, tried, refine.count, refused)
        if not refine.enabled or (screen is None and own_models):
            return
        # Nothing verified so far: once more, for at most refine.count grasps, with shifts up to
        # retry_shift across the closing direction, and on the survey more boldly (retry_slack;
        # a screened candidate clear now comes first).
        wide = replace(refine, max_shift=refine.retry_shift)
        retry = (self.whole_refiner().with_config(wide) if screen is None else
                 GraspRefiner.for_verifier(around, verifier.config, wide, verifier.gripper,
                                           slack=refine.retry_slack))
        budget = refine.count
        for cand in candidates:
            if budget <= 0:
                break
            if (screen is not None and not screen.clear(cand) and retry.clear(cand)
                    and refused(cand) is None):
                budget -= 1
                yield cand, verifier.verify(cand, rc), False
            for found in self._refinements(copy.copy(retry), cand, rc, tried, budget, refused):
                budget -= 1
                yield found

    def _refinements(self, refiner: GraspRefiner, cand: Sequence[float], rc: tuple[int, int],
                     tried: list[TrayGrasp], count: int,
                     refused: Callable[[Sequence[float]], Verdict | None] = lambda g: None
                     ) -> Iterator[tuple[TrayGrasp, Verdict, bool]]:
        """(grasp, Verdict, True) for up to `count` refinements of `cand` by `refiner`, each
        distinct from those in `tried` (which it extends) and verified (or `refused`'s Verdict
        without a view); the refiner sees each one's own model, if it has one, before it
        proposes the next."""
        for _ in range(count):
            found = refiner.refine(cand, rc, exclude=tried)
            if not found:
                break
            tried.append(found[0])
            if (no := refused(found[0])) is not None:
                yield found[0], no, True
                continue
            yield found[0], self.verifier.verify(found[0], rc), True
            model = self.verifier.grasp_model(found[0], rc)
            if model is not None:
                refiner.see(model)
