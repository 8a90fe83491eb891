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
    assert {m for m in loaded if m.startswith("world")} == {"world", "world.protocol", "world.protocol.scenario"}


def test_the_check_can_see_the_simulation_when_it_is_imported():
    assert "pymunk" in imported_modules("world.sim")


def test_the_agent_command_line_does_not_load_the_sensor_compiler():
    """`vchain agent` builds the whole command-line parser, which imports the simulation's modules; numba (about
    100 MB resident) must still stay out of an agent process: only a SensorModel loads it."""
    parsed = imported_modules("tools.cli") | imported_modules("tools.cli; tools.cli.build_parser()")
    assert "world.sensors" in parsed and "numba" not in parsed and "world.sensor_kernels" not in parsed


def test_a_sensor_model_loads_the_compiled_kernels():
    code = "world.sensors; from world.protocol.scenario import Scenario; world.sensors.SensorModel(Scenario())"
    assert {"numba", "world.sensor_kernels"} <= imported_modules(code)
