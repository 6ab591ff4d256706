"""Map and scenario files read by the commands, with what their loaders noted (text ignored
after a MovingAI map's rows or a scenario file's last scenario) said on stderr."""

from __future__ import annotations

import sys

from ..maps import load_map, load_scenarios


def _say_notes(notes) -> None:
    for line in notes:
        print(f"gridnav: note: {line}", file=sys.stderr)


def read_map(path):
    """:func:`gridnav.maps.load_map` of ``path``, its notes (text ignored after a MovingAI map's
    rows) printed on stderr."""
    gmap = load_map(path)
    _say_notes(gmap.notes)
    return gmap


def read_scenarios(path):
    """:func:`gridnav.maps.load_scenarios` of ``path``, its notes printed on stderr."""
    scens = load_scenarios(path)
    _say_notes(scens.notes)
    return scens
