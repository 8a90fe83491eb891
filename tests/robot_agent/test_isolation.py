"""A robot agent imports nothing of the world but its wire protocol (keys, messages, scenario types)."""
from __future__ import annotations

import json
import subprocess
import sys

WORLD_INTERNALS = ("pymunk", "world.sim", "world.physics", "world.sensors", "world.referee", "world.loop",
                   "world.node")


def imported_modules(*modules: str) -> set[str]:
    code = ("import sys, json\n" + "".join(f"import {m}\n" for m in modules)
            + "print(json.dumps(sorted(sys.modules)))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(json.loads(result.stdout))


def test_the_agent_process_never_imports_the_simulation():
    loaded = imported_modules("robot_agent.node", "robot_agent.agent", "robot_agent.behaviours",
                              "robot_agent.policies")
    assert not [m for m in WORLD_INTERNALS if m in loaded]
    assert "world.protocol.scenario" in loaded
    world_modules = {m for m in loaded if m.startswith("world") and not m.startswith("world.protocol.")}
    assert world_modules == {"world", "world.protocol"}


def test_the_check_can_see_the_simulation_when_it_is_imported():
    assert "pymunk" in imported_modules("world.sim")


def test_the_agent_command_line_does_not_load_the_simulation():
    """`vchain agent` builds the whole command-line parser, which imports every command's module (bench,
    experiments, view, ...); neither the simulation nor numba (about 100 MB resident) may come with them into an
    agent process."""
    parsed = imported_modules("tools.cli") | imported_modules("tools.cli; tools.cli.build_parser()")
    assert {"tools.bench.scaling", "tools.experiments.experiments", "tools.recording.view"} <= parsed
    assert not [m for m in WORLD_INTERNALS + ("numba", "world.sensor_kernels") if m in parsed]


def test_a_sensor_model_loads_the_compiled_kernels():
    code = "world.sensors; from world.protocol.scenario import Scenario; world.sensors.SensorModel(Scenario())"
    assert {"numba", "world.sensor_kernels"} <= imported_modules(code)
