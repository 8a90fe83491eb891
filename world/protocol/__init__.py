"""The wire contract between world, agents and tools: key expressions, message types and validating msgpack codec.

`from world import protocol as wire` is the one import both sides use; the parts live in small modules:

    keys.py       key expressions under a namespace (`<ns>/robot/<id>/obs`, ...), namespace and robot-id checks
    messages.py   the frozen message types, each with a validator per field
    checks.py     those validators and ProtocolError
    codec.py      encode, decode (validating), peek and as_received, with the fast paths of every tick's messages
    scenario.py   the typed configuration (TOML -> dataclasses)
    session.py    the Zenoh session settings every process uses (imports zenoh only inside its functions)

Importing this package must import neither zenoh nor pymunk nor any other world module.
"""
from __future__ import annotations

from world.protocol.checks import MAX_SPEED_ABS, ProtocolError
from world.protocol.codec import MAX_PAYLOAD_BYTES, PROTOCOL_VERSION, as_received, decode, encode, peek
from world.protocol.keys import DEFAULT_NAMESPACE, Keys, check_namespace, robot_id_of, robot_index, valid_robot_id
from world.protocol.messages import (AgentStatus, ArrivalEvent, Command, JoinEvent, Observation, Progress,
                                     RemovalEvent, RunEvent, SetValues, ValuesEvent, ValuesReply, WorldConfig,
                                     WorldState, message, message_types)

__all__ = [
    "DEFAULT_NAMESPACE", "MAX_PAYLOAD_BYTES", "MAX_SPEED_ABS", "PROTOCOL_VERSION", "AgentStatus", "ArrivalEvent",
    "Command", "JoinEvent", "Keys", "Observation", "Progress", "ProtocolError", "RemovalEvent", "RunEvent",
    "SetValues", "ValuesEvent", "ValuesReply", "WorldConfig", "WorldState", "as_received", "check_namespace",
    "decode", "encode", "message", "message_types", "peek", "robot_id_of", "robot_index", "valid_robot_id",
]
