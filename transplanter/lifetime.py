"""Diagrams that can be freed: pydrake keeps a diagram with a Python LeafSystem alive forever.

Two references keep such a diagram alive in pydrake 1.51 (drake issue #22515), neither of
which Python's garbage collector can see through: each callback a LeafSystem declares (an
output's calc, an event's handler) is a bound method of the system held by the system's own
C++ half, and pydrake ties a diagram and its systems (and their ports) together through the
`_pydrake_internal_ref_cycle_peers` sets of each. A process that builds one diagram a tray then
keeps every tray's plant, SceneGraph, render engines, detector and verifier (hundreds of MB a
tray).

`MortalLeafSystem` declares its callbacks through weak references to itself, and
`release(diagram)` empties the peer sets of the diagram and of everything tied to it, after
which the diagram, its systems and what they hold are freed with the last Python reference to
them. A released diagram must not be used again.
"""

from __future__ import annotations

import weakref

from pydrake.systems.framework import LeafSystem

PEERS = "_pydrake_internal_ref_cycle_peers"
"""The attribute in which pydrake keeps the objects an object's lifetime is tied to."""


def _weak(owner, callback):
    """`callback`, or, when it is a bound method of `owner`, a function that calls it through a
    weak reference (so the callback does not keep its system alive)."""
    if getattr(callback, "__self__", None) is not owner:
        return callback
    method = weakref.WeakMethod(callback)

    def call(*args):
        return method()(*args)

    return call


class MortalLeafSystem(LeafSystem):
    """A LeafSystem whose declared callbacks hold it weakly (the module docstring): the Declare
    methods the project's systems use, with the same arguments as LeafSystem's."""

    def DeclareVectorOutputPort(self, name, model, calc, *args, **kwargs):
        return super().DeclareVectorOutputPort(name, model, _weak(self, calc), *args, **kwargs)

    def DeclareAbstractOutputPort(self, name, alloc, calc, *args, **kwargs):
        return super().DeclareAbstractOutputPort(name, _weak(self, alloc), _weak(self, calc),
                                                 *args, **kwargs)

    def DeclarePeriodicUnrestrictedUpdateEvent(self, period_sec, offset_sec, update):
        return super().DeclarePeriodicUnrestrictedUpdateEvent(period_sec, offset_sec,
                                                              _weak(self, update))

    def DeclarePeriodicPublishEvent(self, period_sec, offset_sec, publish):
        return super().DeclarePeriodicPublishEvent(period_sec, offset_sec, _weak(self, publish))

    def DeclareInitializationUnrestrictedUpdateEvent(self, update):
        return super().DeclareInitializationUnrestrictedUpdateEvent(_weak(self, update))


def release(diagram, *outside) -> None:
    """Untie `diagram` from its systems and everything pydrake tied to them (the module
    docstring), and so the systems `outside` it (built but never added to it), so that all of
    it is freed once nothing else refers to it. None of them is to be used afterwards."""
    todo, seen = [diagram, *diagram.GetSystems(), *outside], set()
    while todo:
        item = todo.pop()
        if id(item) in seen:
            continue
        seen.add(id(item))
        peers = getattr(item, PEERS, None)
        if peers:
            todo.extend(peers)
            peers.clear()
