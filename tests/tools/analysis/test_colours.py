"""The one circuit palette is what its module says: matplotlib's tab10 colours, circuit 1 red, circuit 2 blue."""
from __future__ import annotations

import pytest
from matplotlib.colors import to_hex, to_rgba

from tools.analysis.colours import CIRCUIT_HEX, NO_CIRCUIT_HEX, rgba


def test_the_circuit_palette_is_tab10_in_its_documented_order():
    names = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")
    assert CIRCUIT_HEX == tuple(to_hex(name) for name in names)
    assert len(set(CIRCUIT_HEX + (NO_CIRCUIT_HEX,))) == len(CIRCUIT_HEX) + 1   # none looks like "no circuit"


@pytest.mark.parametrize("colour", CIRCUIT_HEX + (NO_CIRCUIT_HEX,))
def test_rgba_reads_hex_as_matplotlib_does(colour):
    assert rgba(colour) == pytest.approx(to_rgba(colour))
