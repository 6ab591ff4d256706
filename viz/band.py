"""The text band on top of each frame: episode, backend, step, the move and its optimal moves,
the outcome, then both backends' readings of the shown state with the directions where they
disagree. Drawn with OpenCV's Hershey font, each line shrunk to fit the frame's width."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from gridnav.directions import NAMES

from .layers import solid
from .scene import COLORS, bgr

if TYPE_CHECKING:
    from .render import FrameState

_CHAR_W: list = []
"""Cached per-character widths of FONT_HERSHEY_SIMPLEX at scale 1, pixels."""


def _text_width(text: str, scale: float) -> float:
    """Width of ``text`` in FONT_HERSHEY_SIMPLEX at ``scale`` (per-character widths, cached)."""
    import cv2

    if not _CHAR_W:
        lut = np.full(256, 20.0)
        for c in range(32, 127):
            lut[c] = cv2.getTextSize(chr(c) * 10, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)[0][0] / 10.0
        _CHAR_W.append(lut)
    return scale * float(_CHAR_W[0][np.frombuffer(text.encode("ascii", "replace"), np.uint8)].sum())


def _fit_text(img, text, org, scale, color, max_w):
    """putText, shrunk so the line fits in ``max_w`` pixels."""
    import cv2

    tw = _text_width(text, scale)
    if tw > max_w:
        scale *= max_w / tw
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def band(state: "FrameState", width: int, height: int) -> np.ndarray:
    """The text band: episode, backend, step, move (optimal moves) and outcome; then the grid
    and physics readings of the shown state, with the directions that disagree."""
    import cv2

    t = state.track
    ep = t.episode
    img = solid(height, width, COLORS["panel"])
    s = state.step
    fs = 0.42 if height < 48 else 0.48
    lines = 3 if height >= 48 else 2
    line_h = height / lines
    head = f"episode {state.index + 1}/{state.total}  {t.backend}  step {s}/{t.steps}"
    if s < t.steps:
        head += f"  move {t.move_text(s)}"
    outcome = f"outcome: {ep.outcome}" if state.final else "running"
    color_out = (120, 220, 120) if ep.outcome == "success" else (90, 110, 240)
    font = cv2.FONT_HERSHEY_SIMPLEX
    tw = int(math.ceil(_text_width(outcome, fs)))
    y1 = int(line_h * 0.78)
    cv2.putText(img, outcome, (width - tw - 8, y1), font, fs, color_out if state.final else (180, 180, 180), 1,
                cv2.LINE_AA)
    _fit_text(img, head, (8, y1), fs, bgr(COLORS["text"]), width - tw - 28)
    rows = [("grid", t.grid.readings[s])]
    if t.physics is not None:
        rows.append(("physics", t.physics.readings[s]))
    for k, (name, r) in enumerate(rows[: lines - 1]):
        fmt = "{:.0f}" if name == "grid" else "{:.2f}"
        text = f"{name:<8}" + "  ".join(f"{NAMES[i]} {fmt.format(r[i])}" for i in range(8))
        if name != "grid" and t.disagree[s].any():
            text += "   disagree: " + " ".join(NAMES[i] for i in range(8) if t.disagree[s, i])
        _fit_text(img, text, (8, int(line_h * (k + 1) + line_h * 0.72)), fs * 0.92, (215, 215, 215), width - 16)
    return img


