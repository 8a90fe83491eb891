"""Real recordings for the tests of the recording and analysis tools: short in-process runs written by the
RecordingWriter, and what `vchain render` draws of one."""
from __future__ import annotations

from pathlib import Path

from tools.analysis.render import RunData, run_data
from tools.recording.reader import open_recording, read_run
from tools.recording.recorder import RecordingWriter, world_config_payload
from tools.run.inproc import default_agents, run_inproc
from world import protocol as wire
from world.protocol.scenario import Scenario


def make_recording(path: Path, robots: int = 2, sim_seconds: float = 60.0, seed: int = 1,
                   namespace: str = wire.DEFAULT_NAMESPACE, on_tick=None, config: bool = True,
                   **writer_options) -> RecordingWriter:
    """A real run of `robots` Q-learning robots, recorded as `vchain run --transport inproc` records it.

    What `on_tick(loop)` returns (e.g. the removal event of `loop.on_leave`) is recorded, as the world publishes it."""
    scenario = Scenario()
    with RecordingWriter(path, metadata={"namespace": namespace}, **writer_options) as writer:
        if config:   # as the recorder does since it records the world's config
            writer.write(wire.Keys(namespace).config, world_config_payload(scenario))

        def tick(loop) -> None:
            for key, message in (on_tick(loop) if on_tick is not None else None) or []:
                writer.write(key, wire.encode(message))
        run_inproc(scenario, default_agents(robots, seed=seed), seed, sim_seconds, namespace, sink=writer.write,
                   on_tick=tick)
    return writer


def cut_mid_chunk(source: Path, target: Path, fraction: float = 0.6) -> int:
    """Copy `source` cut inside a chunk record (not at a record boundary); returns the size kept."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    data = source.read_bytes()
    chunks = []   # (start, end) of every chunk record
    with open(source, "rb") as stream:
        stream.seek(8)
        for record in StreamReader(stream, skip_magic=True, emit_chunks=True).records:
            if isinstance(record, Chunk):
                end = stream.tell()
                length = 1 + 8 + 8 + 8 + 8 + 4 + 4 + len(record.compression.encode()) + 8 + len(record.data)
                chunks.append((end - length, end))
    start, end = next(c for c in chunks if c[1] >= len(data) * fraction)
    size = start + (end - start) // 2
    target.write_bytes(data[:size])
    return size


def load_for_render(path: Path) -> RunData:
    """What `vchain render` draws of a recording: the reader's info and run (with states), as render takes them."""
    return run_data(open_recording(path), read_run(path, states=True))
