"""RGB frames of the arena and the robots for the environment's render(), drawn as `vchain render` draws them."""
from __future__ import annotations

import numpy as np

from tools.analysis.render import RunData, draw_arena, draw_robot
from world import protocol as wire
from world.protocol.scenario import Scenario

FRAME_INCHES, FRAME_DPI = (8.0, 5.6), 80   # 640 x 448 pixels


class Frame:
    """One matplotlib figure, its arena drawn again only when the task values change."""

    def __init__(self, scenario: Scenario):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.scenario = scenario
        self.figure = Figure(figsize=FRAME_INCHES, dpi=FRAME_DPI, layout="constrained")
        self.canvas = FigureCanvasAgg(self.figure)
        self.axes = self.figure.add_subplot()
        self._values: tuple[float, ...] | None = None
        self._robots: list = []

    def draw(self, state: wire.WorldState, circuits: dict[str, int], values: tuple[float, ...]) -> np.ndarray:
        """The frame of one world state; `circuits`: the circuit of each robot's last arrival."""
        run = RunData(None, self.scenario, True, {}, [], tuple(values))
        if values != self._values:
            self.axes.clear()
            self._robots = []
            draw_arena(self.axes, run)
            self._values = tuple(values)
        for artist in self._robots:
            artist.remove()
        self._robots = []
        for robot_id, (x, y, theta) in zip(state.robot_ids, state.poses):
            self._robots.extend(draw_robot(self.axes, run, x, y, theta, circuits.get(robot_id, 0), robot_id))
        self.axes.set_title(f"t = {state.stamp_ns / 1e9:.1f} s simulated, {len(state.robot_ids)} robots")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
