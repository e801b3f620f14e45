"""The simulated sensors of a pick checked after it happens: what the tray and the fingers show.

`PickSensor` is the simulation's side of planning.pick_check. It keeps the tray as it stands
now (the truth after every lift so far, sim.pick_outcome.after_lift with the outcome
sim.faults.FaultSampler.pick_outcome draws for each cell and attempt, the very draw the
SeedlingCarrier makes at the grip) and renders, with the scenario's depth faults:

* `cell_view`: the head camera over a cell after its lift, through a SimulatedHeadCamera of its
  own that shows only the cell's neighbourhood (sim.pick_outcome.around: cheap to render);
* `gripper_view`: the gripper camera (sim.camera.GripperCameraConfig, on the table; a head's
  grippers each over one of a row of them) under the fingers, on a renderer of its own that
  shows what they hold: the lifted plug, moved as the fingers moved since the grip (nothing
  after a slip or a drop).

A head lifts several cells at once: `lift` each, then `show` each cell before its view.

The machine asks for images as it asks its head camera (transplanter.head_camera.HeadCamera);
it never reads the outcome or the world.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from planning.world_model import WorldModel, moved_parts
from sim.camera import gripper_camera_model
from sim.faults import FaultSampler
from sim.pick_outcome import after_lift, around
from transplanter.carry import X_WG_of
from transplanter.head_camera import SimulatedHeadCamera
from transplanter.scenario import Scenario


class PickSensor:
    """See the module docstring. world: the tray as it stands (frame T), X_WN (4, 4) its nominal
    pose in the world, X_NT where it stands in that frame; sampler: the depth faults' noise."""

    def __init__(self, scenario: Scenario, world: WorldModel, X_WN: np.ndarray,
                 X_NT: np.ndarray, sampler: FaultSampler):
        from sim.renderer import TrayRenderer

        self.world = world
        self.sampler = sampler
        self.config = scenario.pick_check.gripper_camera
        self.head = SimulatedHeadCamera(scenario, around(world, (0, 0)), X_WN, X_NT, sampler)
        self.X_WT = self.head.X_WT
        self.lifted: dict[tuple[int, int], tuple] = {}  # what the fingers of a cell lifted hold
        self.gripper = TrayRenderer(replace(world, parts=()), self.X_WT,
                                    camera_config=scenario.camera, config=scenario.scene)

    def close(self) -> None:
        """Free the renderers (the run is over: nothing is rendered any more)."""
        self.head.close()
        self.gripper = None

    def lift(self, cell: tuple[int, int], attempt: int) -> None:
        """The fingers lift `cell` (row, col) at its `attempt`-th pick (0 the first): the tray
        and what they hold from now on (an empty cell: an air pick, nothing changes)."""
        outcome = self.sampler.pick_outcome(cell, attempt)
        if self.world.cell(*cell).empty:
            outcome = "slipped"
        lift = after_lift(self.world, cell, outcome)
        self.world = lift.world
        self.lifted[tuple(cell)] = () if outcome == "dropped" else lift.lifted
        self.show(cell)

    def show(self, cell: tuple[int, int]) -> None:
        """The head camera shows `cell`'s neighbourhood as the tray stands now."""
        self.head.show(around(self.world, cell))

    def gripper_view(self, q_grip: np.ndarray, q_now: np.ndarray, cell: tuple[int, int],
                     position_W=None) -> np.ndarray:
        """The gripper camera's depth image (H, W) m with the fingers that lifted `cell` at
        gantry state q_now (6,) after gripping at q_grip (6,): what they hold moved rigidly
        with them; a dropped plug has fallen out of view by then. position_W: the camera's
        optical centre (3,) m in the world (None: the config's)."""
        X_WF = X_WG_of(q_now) @ np.linalg.inv(X_WG_of(q_grip)) @ self.X_WT
        held = moved_parts(self.lifted.get(tuple(cell), ()), np.linalg.inv(self.X_WT) @ X_WF)
        self.gripper.set_world(replace(self.world, parts=tuple(held)), self.X_WT)
        config = (self.config if position_W is None else
                  replace(self.config, position_W=tuple(float(v) for v in position_W)))
        camera = gripper_camera_model(config, self.X_WT)
        return self.sampler.depth(self.gripper.render_depth(camera, config))
