"""A resumed run's segments read as one run: each segment up to the next one's checkpoint stamp."""
from __future__ import annotations

from tools.recording import segments
from tools.recording.reader import RECORDING_EPOCH_NS, open_run, read_run_messages, recorded_until
from tools.recording.recorder import RecordingWriter
from world import protocol as wire


def _segment(path, stamps_s) -> None:
    writer = RecordingWriter(path, metadata={"namespace": "seg"})
    for s in stamps_s:
        writer.write("seg/world/progress", wire.encode(wire.Progress(int(s * 10), int(s * 1e9), 0, 1, "running", 0.0)))
    writer.finish()


def test_each_segment_holds_until_the_next_ones_checkpoint_and_the_next_goes_on_after_it(tmp_path):
    _segment(tmp_path / "run.mcap", [1, 2, 3, 4])           # killed after 4 s; checkpoint at 2 s
    assert segments.add_next(tmp_path, 20, 2_000_000_000).file == "run.1.mcap"
    _segment(tmp_path / "run.1.mcap", [2, 3, 4, 5, 6])      # resumed at 2 s (its first message repeats the tick)
    assert segments.add_next(tmp_path, 50, 5_000_000_000).file == "run.2.mcap"
    _segment(tmp_path / "run.2.mcap", [5, 6, 7])
    stamps = [(t - RECORDING_EPOCH_NS) / 1e9 for _, t, _ in read_run_messages(tmp_path / "run.mcap")]
    assert stamps == [1, 2, 3, 4, 5, 6, 7]
    assert recorded_until(tmp_path) == 7_000_000_000
    whole = open_run(tmp_path / "run.mcap")
    assert (whole.start_s, whole.end_s, whole.complete) == (1.0, 7.0, True)
    assert [(p.name, a, u) for p, a, u in segments.segment_parts(tmp_path / "run.1.mcap")] == \
        [("run.1.mcap", None, None)]                        # a later segment alone is read as it is
    assert (tmp_path / "logs" / "resume-2").is_dir()


def _events(path, events) -> None:
    writer = RecordingWriter(path, metadata={"namespace": "seg"})
    for stamp_s, robot in events:
        writer.write("seg/world/event/removal", wire.encode(wire.RemovalEvent(int(stamp_s * 1e9), robot, "test")))
    writer.finish()


def _removals(path) -> list[tuple[float, str]]:
    return [(wire.decode(p).stamp_ns / 1e9, wire.decode(p).robot_id) for _, _, p in read_run_messages(path)]


def test_events_stamped_at_the_cut_are_read_once_whichever_segment_holds_them(tmp_path):
    # r1 removed at the checkpoint's tick before the snapshot (only the killed world has it), r2 after it (both
    # have it: the resumed world removed it again), r3 after it and never flushed by the killed recorder
    _events(tmp_path / "run.mcap", [(1, "r0"), (2, "r1"), (2, "r2"), (3, "r0")])
    segments.add_next(tmp_path, 20, 2_000_000_000)
    _events(tmp_path / "run.1.mcap", [(2, "r2"), (2, "r3"), (4, "r0")])
    assert _removals(tmp_path / "run.mcap") == [(1, "r0"), (2, "r1"), (2, "r2"), (2, "r3"), (4, "r0")]


def test_a_resume_from_before_the_last_one_supersedes_it(tmp_path):
    _segment(tmp_path / "run.mcap", [1, 2, 3, 4, 5])
    segments.add_next(tmp_path, 40, 4_000_000_000)
    _segment(tmp_path / "run.1.mcap", [5, 6])               # killed again before it flushed past 6 s
    segments.add_next(tmp_path, 30, 3_000_000_000)          # so the next resume went back further
    _segment(tmp_path / "run.2.mcap", [4, 5, 6, 7])
    assert [(p.name, a, u) for p, a, u in segments.segment_parts(tmp_path / "run.mcap")] == \
        [("run.mcap", None, 3_000_000_000), ("run.2.mcap", 3_000_000_000, None)]
    stamps = [(t - RECORDING_EPOCH_NS) / 1e9 for _, t, _ in read_run_messages(tmp_path / "run.mcap")]
    assert stamps == [1, 2, 3, 4, 5, 6, 7]


def test_a_damaged_segment_list_is_a_segments_error(tmp_path):
    (tmp_path / "segments.json").write_text("{not json")
    import pytest

    with pytest.raises(segments.SegmentsError, match="not a list of recording segments"):
        segments.segment_parts(tmp_path / "run.mcap")
