"""RunRecord: what the world and the robots published in a run, decoded, as the recording reader collects it."""
from __future__ import annotations

from dataclasses import dataclass, field

from tools.analysis.states import NS_PER_S
from world import protocol as wire

EVENT_TYPES = (wire.ArrivalEvent, wire.JoinEvent, wire.RemovalEvent, wire.ValuesEvent, wire.RunEvent)


@dataclass
class RunRecord:
    """What the world and the robots published in a run, as a recording holds it (decoded, in recorded order)."""
    namespace: str = wire.DEFAULT_NAMESPACE
    events: list = field(default_factory=list)       # the world's events (EVENT_TYPES)
    statuses: list = field(default_factory=list)     # every robot's AgentStatus, one per decision
    states: list = field(default_factory=list)       # WorldState ground truth (only when asked for)
    config: wire.WorldConfig | None = None           # the world's answer on <ns>/world/config
    wall_seconds: float | None = None                # from the world's last Progress report
    rejected: int = 0                                # payloads that did not decode: counted and dropped

    @property
    def joins(self) -> list[tuple[float, str]]:
        return [(e.stamp_ns / NS_PER_S, e.robot_id) for e in self.events if isinstance(e, wire.JoinEvent)]

    @property
    def removals(self) -> list[tuple[float, str, str]]:
        return [(e.stamp_ns / NS_PER_S, e.robot_id, e.reason) for e in self.events
                if isinstance(e, wire.RemovalEvent)]

    @property
    def robots(self) -> list[str]:
        """Robot ids in the order they first joined."""
        return list(dict.fromkeys(robot for _, robot in self.joins))

    @property
    def seed(self) -> int | None:
        return next((e.seed for e in self.events if isinstance(e, wire.RunEvent) and e.phase == "start"), None)

    @property
    def finished(self) -> bool:
        return any(isinstance(e, wire.RunEvent) and e.phase == "finish" for e in self.events)

    def scenario(self):
        """(the recorded world's Scenario, True), or (the default Scenario, False) without a usable config."""
        from world.protocol.scenario import Scenario, ScenarioError, from_dict

        if self.config is not None:
            try:
                return from_dict(self.config.scenario), True
            except ScenarioError:
                pass
        return Scenario(), False

    @property
    def initial_values(self) -> tuple[float, ...] | None:
        first = next((e for e in self.events if isinstance(e, wire.ValuesEvent)), None)
        if first is not None:
            return tuple(first.values)
        return None if self.config is None else tuple(self.config.values)


def circuits_of_targets(record: RunRecord) -> dict[int, int]:
    """Beacon id -> circuit, from the recorded world's beacons and, for a recording without config, its arrivals."""
    scenario, _ = record.scenario()
    circuits = {b.id: b.circuit for b in scenario.beacons}
    circuits.update({e.target: e.circuit for e in record.events if isinstance(e, wire.ArrivalEvent)})
    return circuits
