"""Contacts between the agent and the static shapes, as pymunk's solver reports them.

:class:`ContactLog` installs ``space.on_collision`` callbacks for the agent's collision type
against any other (only static shapes can touch the agent): ``begin`` opens a :class:`Contact` (which shape, where, how deep),
``post_solve`` adds the impulse the solver applied and the deepest overlap seen, ``separate``
closes it. Nothing here tests geometry itself: every figure comes from pymunk's arbiters.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import pymunk

from .geometry import AGENT_TYPE


@dataclass
class Contact:
    """One contact of the agent with a static shape, from its begin to its separation."""

    time: float
    """Simulated seconds (world clock) at the pymunk step the contact began."""
    shape: pymunk.Shape
    """The obstacle box or edge segment touched."""
    point: tuple[float, float]
    """Where it began, on the shape's surface, world units."""
    normal: tuple[float, float]
    """Unit contact normal at the beginning, pointing from the agent to the shape."""
    impulse: float = 0.0
    """Sum of the magnitudes of the impulses the solver applied over the contact (normal and
    friction), mass * cells / s."""
    depth: float = 0.0
    """Deepest overlap pymunk measured over the contact, world units (>= 0)."""
    steps: int = 0
    """pymunk steps during which the contact was solved."""
    open: bool = True
    """Still touching (no ``separate`` yet)."""


class ContactLog:
    """Every contact of one world's agent, in the order they began. ``clock`` returns the world's
    simulated time; ``begins`` and ``pushes`` count contacts begun and solver passes with a
    non-zero impulse (a controller compares them before and after a move)."""

    def __init__(self, space: pymunk.Space, clock: Callable[[], float]):
        self.contacts: list[Contact] = []
        self._open: dict[pymunk.Shape, Contact] = {}
        self._clock = clock
        self.begins = 0
        self.pushes = 0
        space.on_collision(AGENT_TYPE, None, begin=self._begin, post_solve=self._post_solve,
                           separate=self._separate)

    def clear(self) -> None:
        """Forget the record (contacts still touching stay open in pymunk and are re-opened by
        the next ``post_solve``)."""
        self.contacts.clear()
        self._open.clear()

    @property
    def touching(self) -> tuple[Contact, ...]:
        """The contacts open now."""
        return tuple(self._open.values())

    def _begin(self, arbiter: pymunk.Arbiter, space, data) -> None:
        shape = arbiter.shapes[1]  # handler (AGENT_TYPE, any): the agent comes first
        cps = arbiter.contact_point_set
        if cps.points:
            p = cps.points[0].point_b
            point, depth = (float(p.x), float(p.y)), max(0.0, -min(c.distance for c in cps.points))
        else:
            point, depth = (float("nan"), float("nan")), 0.0
        n = cps.normal
        c = Contact(self._clock(), shape, point, (float(n.x), float(n.y)), depth=depth)
        self.contacts.append(c)
        self._open[shape] = c
        self.begins += 1

    def _post_solve(self, arbiter: pymunk.Arbiter, space, data) -> None:
        shape = arbiter.shapes[1]
        c = self._open.get(shape)
        if c is None:  # touching since before a clear(): re-open it
            p = arbiter.contact_point_set.points
            pt = (float(p[0].point_b.x), float(p[0].point_b.y)) if p else (float("nan"), float("nan"))
            n = arbiter.normal
            c = Contact(self._clock(), shape, pt, (float(n.x), float(n.y)))
            self.contacts.append(c)
            self._open[shape] = c
        j = arbiter.total_impulse.length
        c.impulse += j
        c.steps += 1
        pts = arbiter.contact_point_set.points
        if pts:
            d = -min(p.distance for p in pts)
            if d > c.depth:
                c.depth = d
        if j > 0.0:
            self.pushes += 1

    def _separate(self, arbiter: pymunk.Arbiter, space, data) -> None:
        c = self._open.pop(arbiter.shapes[1], None)
        if c is not None:
            c.open = False
