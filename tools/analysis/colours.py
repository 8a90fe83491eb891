"""The circuit colours that both the PNG renderer and the Foxglove scene use, so a circuit looks the same in both.

matplotlib's tab10 values, as hex: circuit 1 (the paper's high-value one by default) red, circuit 2 blue.
"""
from __future__ import annotations

CIRCUIT_HEX = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
NO_CIRCUIT_HEX = "#8c8c8c"   # grey: a robot that has not reached a target yet


def rgba(hex_colour: str) -> tuple[float, float, float, float]:
    """'#rrggbb' as (r, g, b, 1.0) in 0-1."""
    return tuple(int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5)) + (1.0,)
