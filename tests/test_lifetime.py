"""transplanter.lifetime: a diagram with Python LeafSystems is freed once released, and its
systems still work while it lives."""

from __future__ import annotations

import gc
import weakref

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem

from transplanter.context_log import declare_log, log_of
from transplanter.lifetime import MortalLeafSystem, release


class _Counting:
    """Counts its updates in its state, outputs the count and a label, tallies its publishes."""

    def __init__(self):
        super().__init__()
        self.payload = np.zeros(1000)
        self.published = 0
        self._count = self.DeclareAbstractState(AbstractValue.Make(0))
        self.DeclareVectorOutputPort("count", BasicVector(1), self._calc_count)
        self.DeclareAbstractOutputPort("label", lambda: AbstractValue.Make(""), self._calc_label)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.1, 0.0, self._update)
        self.DeclarePeriodicPublishEvent(0.25, 0.0, self._publish)

    def _calc_count(self, context, output):
        output.SetFromVector([context.get_abstract_state(self._count).get_value()])

    def _calc_label(self, context, output):
        output.set_value(f"n={context.get_abstract_state(self._count).get_value()}")

    def _update(self, context, state):
        n = context.get_abstract_state(self._count).get_value()
        state.get_mutable_abstract_state(self._count).set_value(n + 1)
        return EventStatus.Succeeded()

    def _publish(self, context):
        self.published += 1
        return EventStatus.Succeeded()


class Counter(_Counting, MortalLeafSystem):
    """_Counting on a MortalLeafSystem."""


class PlainCounter(_Counting, LeafSystem):
    """_Counting on a plain LeafSystem (callbacks held strongly): the reference."""


def _run(kind=Counter) -> tuple[LeafSystem, object, float, str]:
    builder = DiagramBuilder()
    counter = builder.AddSystem(kind())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(1.0)
    ctx = counter.GetMyContextFromRoot(simulator.get_context())
    count = float(counter.GetOutputPort("count").Eval(ctx)[0])
    label = counter.GetOutputPort("label").Eval(ctx)
    return counter, diagram, count, label


def test_a_mortal_systems_callbacks_run_as_declared():
    counter, diagram, count, label = _run()
    plain, _, plain_count, plain_label = _run(PlainCounter)
    assert count == plain_count > 10 and label == plain_label == f"n={int(count)}"
    assert counter.published == plain.published >= 4
    release(diagram)


def test_a_released_diagram_and_its_systems_are_freed():
    counter, diagram, _, _ = _run()
    system, whole, payload = weakref.ref(counter), weakref.ref(diagram), counter.payload
    held = weakref.ref(payload) if hasattr(payload, "__weakref__") else None
    del payload
    release(diagram)
    del counter, diagram
    gc.collect()
    assert system() is None and whole() is None
    assert held is None or held() is None


class Logging(MortalLeafSystem):
    """A system with a log in its Context (transplanter.context_log), as the planner's."""

    def __init__(self):
        super().__init__()
        self._log = declare_log(self, "log", list)
        self.DeclarePeriodicUnrestrictedUpdateEvent(0.1, 0.0, self._update)

    def _update(self, context, state):
        log_of(self, self._log, context).append(context.get_time())
        return EventStatus.Succeeded()


def test_a_system_with_a_context_log_is_freed_and_its_log_kept_in_the_context():
    builder = DiagramBuilder()
    logging = builder.AddSystem(Logging())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.35)
    log = log_of(logging, logging._log, logging.GetMyContextFromRoot(simulator.get_context()))
    assert len(log) >= 3 and log == sorted(log)
    system = weakref.ref(logging)
    release(diagram)
    del logging, diagram, simulator
    gc.collect()
    assert system() is None


def test_a_whole_tray_system_is_freed_once_closed():
    from sim.renderer import TrayRenderer
    from transplanter.head_camera import SimulatedHeadCamera
    from transplanter.scenario import default_scenario
    from transplanter.system import build_system, run_system

    scenario = default_scenario(tray_type=32, seed=3, perception="oracle", verify="truth")
    with build_system(scenario.with_overrides(max_cells=2)) as system:
        run = run_system(system, progress=False)
        parts = [weakref.ref(getattr(system, name))
                 for name in ("diagram", "perception", "planner", "carrier")]
        # The simulated sensors' renderers (the pick checks' head and gripper cameras).
        found = [v for s in system.sensors for v in vars(s).values()]
        found = [v.renderer if isinstance(v, SimulatedHeadCamera) else v for v in found]
        renderers = [weakref.ref(v) for v in found if isinstance(v, TrayRenderer)]
        del found
    assert system.diagram is None and len(run.records) == 2
    gc.collect()
    assert all(part() is None for part in parts)
    # The run keeps its records and its planner, which refers to the sensors, but not to their
    # renderers.
    assert run.planner is not None and len(renderers) == 2
    assert all(r() is None for r in renderers)


def test_a_head_run_frees_its_playback_and_its_unseen_carriers():
    from planning.motion import Segment
    from transplanter.head_system import HeadPlayback
    from transplanter.scenario import default_scenario
    from transplanter.system import simulate

    pots = [[0.34, -0.025, 0.025, 0.0], [0.34, 0.025, 0.025, 0.0]]
    scenario = default_scenario(tray_type=128, seed=11, perception="oracle", verify="truth",
                                head={"grippers": 2}, destination={"place_poses_W": pots},
                                max_cells=4)
    run = simulate(scenario, progress=False)
    assert sum(r.grasp is not None for r in run.records) >= 1
    del run
    gc.collect()
    alive = [o for o in gc.get_objects() if type(o) in (HeadPlayback, Segment)]
    assert not alive
