"""A log kept in a Drake Context: what a LeafSystem's events record as a run goes on.

The Simulator copies a LeafSystem's State (a deep copy of each abstract value) at every one of
its unrestricted updates, so a State that grew with the run (every pick's record, every
carrier event) would make each step dearer than the last. A system keeps such a record where
Drake's own VectorLogSink keeps its samples: in a cache entry that nothing invalidates,
allocated empty with each Context (and copied with it), appended to by the system's events and
read after the run. Its State then holds only what the next step needs, a few numbers. A log
that holds what cannot be copied (the planner's FCL models and Ruckig trajectories) makes a
Context cloned mid-run raise rather than share it.
"""

from __future__ import annotations

from collections.abc import Callable

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import CacheIndex, LeafSystem, ValueProducer


def declare_log(system: LeafSystem, name: str, make: Callable[[], object]) -> CacheIndex:
    """A log of `system` in each of its Contexts, made empty by `make()` (a new object each
    time; it is copied with the Context, so it must copy cheaply while empty). The index, not
    the CacheEntry, is what a system keeps: pydrake ties a CacheEntry's lifetime to its system,
    so a system holding its own entry is never freed (transplanter.lifetime)."""
    entry = system.DeclareCacheEntry(
        name, ValueProducer(allocate=lambda: AbstractValue.Make(make()),
                            calc=lambda context, value: None),
        prerequisites_of_calc={system.nothing_ticket()})
    return entry.cache_index()


def log_of(system: LeafSystem, index: CacheIndex, context) -> object:
    """The log `index` (declare_log) of `system` holds in `context` (the system's own Context),
    to read or append to."""
    entry = system.get_cache_entry(index)
    return entry.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
