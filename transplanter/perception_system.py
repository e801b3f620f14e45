"""The perception LeafSystem: at t = 0 it images the tray and keeps what perception saw.

`PerceptionSystem` has an initialization event (run by Simulator.Initialize) that reads the
RgbdSensor's colour image (lrgn only) and depth image (where a mode needs it: depth
verification overhead or with refinement, else only when perception asks for it), each
through the scenario's image faults (sim.faults.FaultSampler), hands them to the plain
perception step (transplanter.tray_perception.TrayPerception) and stores its PerceptionResult
in its abstract state; its output port `candidates` is that result. Oracle and fixed runs
with truth verification render nothing at t = 0.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from sim.faults import FaultSampler
from transplanter.lifetime import MortalLeafSystem
from transplanter.tray_perception import PerceptionResult, TrayPerception


class PerceptionSystem(MortalLeafSystem):
    """See the module docstring. Inputs `color_image` (ImageRgba8U) and `depth_image`
    (ImageDepth32F) from the RgbdSensor; output `candidates` (PerceptionResult). step: the
    tray's TrayPerception; sampler: the faults' noise on the tray camera's images (shared with
    the simulated head camera's, so that the draws come in the order the cameras image)."""

    def __init__(self, step: TrayPerception, sampler: FaultSampler):
        super().__init__()
        self.step = step
        self.sampler = sampler
        self.color_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U()))
        self.depth_port = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F()))
        nothing = step.nothing()
        self._index = self.DeclareAbstractState(AbstractValue.Make(nothing))
        self.DeclareAbstractOutputPort(
            "candidates", lambda: AbstractValue.Make(nothing), self._calc_candidates,
            prerequisites_of_calc={self.abstract_state_ticket(self._index)})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._perceive)

    def result(self, context) -> PerceptionResult:
        """The PerceptionResult in this system's `context`."""
        return context.get_abstract_state(self._index).get_value()

    def _calc_candidates(self, context, output) -> None:
        output.set_value(self.result(context))

    def _perceive(self, context, state):
        sc = self.step.scenario
        rgb = depth = None
        if sc.perception.mode == "lrgn":
            rgb = self.sampler.color(
                np.ascontiguousarray(self.color_port.Eval(context).data[:, :, :3]))

        def read_depth():
            return self.sampler.depth(np.array(self.depth_port.Eval(context).data[:, :, 0]))

        if sc.verify == "depth" and (sc.depth_source == "overhead" or sc.refine.enabled):
            depth = read_depth()
        result = self.step.perceive(rgb, depth, depth_later=read_depth)
        state.get_mutable_abstract_state(self._index).set_value(result)
        return EventStatus.Succeeded()
