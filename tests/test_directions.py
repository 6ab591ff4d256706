"""gridnav.directions: the one source of truth for index <-> (dx, dy) <-> name (docs/design.md order)."""

import math

import numpy as np
import pytest

from gridnav import directions as d
from gridnav.errors import ConfigError


def test_names_in_design_order():
    assert d.NAMES == ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
    assert d.INDEX == {"N": 0, "NE": 1, "E": 2, "SE": 3, "S": 4, "SW": 5, "W": 6, "NW": 7}


def test_deltas_exact():
    expected = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]
    assert list(zip(d.DX.tolist(), d.DY.tolist())) == expected
    for i, (dx, dy) in enumerate(expected):
        assert d.delta(i) == (dx, dy)
        assert isinstance(d.delta(i)[0], int)
        assert d.from_delta(dx, dy) == i


def test_opposites_and_clockwise():
    # i + 4 is the opposite direction; consecutive indices turn 45 degrees clockwise.
    for i in range(8):
        dx, dy = d.delta(i)
        assert d.delta((i + 4) % 8) == (-dx, -dy)
        bearing = math.atan2(dx, dy) % (2 * math.pi)  # clockwise from north
        assert bearing == pytest.approx(i * math.pi / 4, abs=1e-12)


def test_diagonal_flags_and_step_lengths():
    assert d.IS_DIAGONAL.tolist() == [False, True, False, True, False, True, False, True]
    assert d.STEP_LENGTH.tolist() == [1.0, math.sqrt(2.0)] * 4
    assert d.STEP_LENGTH.dtype == np.float64


@pytest.mark.parametrize("dx, dy", [(0, 0), (2, 0), (0, -2), (1, 2)])
def test_from_delta_rejects_non_moves(dx, dy):
    with pytest.raises(ValueError, match="not one of the 8 moves"):
        d.from_delta(dx, dy)


def test_rule_codes():
    assert d.DIAGONAL_RULES == ("free", "no-corner-cut")
    assert d.rule_code("free") == 0
    assert d.rule_code("no-corner-cut") == 1


@pytest.mark.parametrize("bad", ["Free", "diag", "", None, 0])
def test_rule_code_rejects_unknown(bad):
    with pytest.raises(ConfigError) as info:
        d.rule_code(bad)
    assert info.value.field == "diagonal"
    assert "diagonal" in str(info.value) and "no-corner-cut" in str(info.value)
