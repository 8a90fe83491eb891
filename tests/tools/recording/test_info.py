"""`vchain info`, `vchain recover` and `vchain analyze` on real recordings: whole, cut mid-chunk, and left by a
writer killed with SIGKILL; and files that are no recording at all."""
from __future__ import annotations

import json
import signal
import subprocess
import textwrap
import warnings
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from tools.recording.reader import TruncatedRecordingWarning, inspect, read_recording
from tools.recording.recover import recover
from world import protocol as wire

from tests.processes import PYTHON, assert_one_line_error, vchain

from tests.tools.recordings import cut_mid_chunk, make_recording


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, dict[str, int]]:
    path = tmp_path_factory.mktemp("info") / "run.mcap"
    writer = make_recording(path, robots=2, sim_seconds=60.0)
    return path, {**writer.counts, **getattr(writer, "foxglove_counts", {})}   # raw and Foxglove channels


@pytest.fixture(scope="module")
def cut(run, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cut") / "cut.mcap"
    cut_mid_chunk(run[0], path, 0.6)
    return path


def read_quietly(path: Path) -> list[tuple[str, int, bytes]]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)
        return list(read_recording(path))


def indexed_messages(path: Path) -> list[tuple[str, int, bytes, int]]:
    """Every message through mcap's own indexed reader (fails on an unindexed file)."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None and reader.get_summary().chunk_indexes
        return [(channel.topic, message.log_time, message.data, message.sequence)
                for _, channel, message in reader.iter_messages(log_time_order=False)]


# ---------------------------------------------------------------- info
def test_info_counts_equal_the_writers_counts(run):
    path, counts = run
    result = vchain("info", "--json", path)
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["indexed"] and info["complete"] and info["truncation"] is None
    assert {topic: c["messages"] for topic, c in info["channels"].items()} == counts
    assert info["messages"] == sum(counts.values())
    assert info["channels"]["vc/robot/r0/obs"]["schema"] == "Observation"
    assert info["channels"]["vc/world/config"]["schema"] == "WorldConfig"
    assert info["robots"] == ["r0", "r1"] and info["finished"] and info["seed"] == 1
    assert info["duration_s"] == pytest.approx(60.0)
    text = vchain("info", path)
    assert text.returncode == 0
    assert "complete, indexed" in text.stdout
    assert f"messages    {sum(counts.values()):,} on {len(counts)} channels" in text.stdout
    assert "vc/robot/r1/cmd" in text.stdout and "60.0 s" in text.stdout


def test_info_of_a_cut_file_counts_what_is_readable(run, cut):
    readable = read_quietly(cut)
    assert 0 < len(readable) < sum(run[1].values())
    info = inspect(cut)
    assert not info.indexed and not info.complete and info.truncation
    assert info.messages == len(readable)
    per_topic: dict[str, int] = {}
    for topic, _, _ in readable:
        per_topic[topic] = per_topic.get(topic, 0) + 1
    assert {t: c.messages for t, c in info.channels.items() if c.messages} == per_topic
    assert info.readable_bytes < info.size_bytes == cut.stat().st_size
    assert not info.finished and info.robots == ["r0", "r1"]
    text = vchain("info", cut)
    assert text.returncode == 0, text.stderr
    assert "TRUNCATED" in text.stdout and f"{len(readable):,} messages up to byte" in text.stdout


# ---------------------------------------------------------------- recover
def test_recover_of_a_file_cut_mid_chunk_keeps_every_message_up_to_the_break(run, cut, tmp_path):
    with pytest.raises(Exception):
        make_reader(open(cut, "rb")).get_summary()   # really unindexed
    fixed = tmp_path / "fixed.mcap"
    result = vchain("recover", cut, "-o", fixed)
    assert result.returncode == 0, result.stderr
    readable = read_quietly(cut)
    assert f"recovered {len(readable):,} messages" in result.stdout
    recovered = indexed_messages(fixed)
    assert [(t, log, data) for t, log, data, _ in recovered] == readable
    original = indexed_messages(run[0])
    assert recovered == original[:len(recovered)]   # times, payloads and sequence numbers kept
    info = inspect(fixed)
    assert info.indexed and info.complete and info.metadata["vchain"]["namespace"] == "vc"
    assert info.metadata["vchain.recovered"]["source"] == "cut.mcap"


def test_recover_of_a_complete_file_copies_it(run, tmp_path):
    result = vchain("recover", run[0], "-o", tmp_path / "copy.mcap")
    assert result.returncode == 0 and "already complete" in result.stdout
    assert indexed_messages(tmp_path / "copy.mcap") == indexed_messages(run[0])


_KILLED_WRITER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from tests.tools.recordings import make_recording

    def on_tick(loop):
        if loop.world.tick % 100 == 0:
            print(loop.world.tick, flush=True)

    make_recording(Path(sys.argv[1]), robots=2, sim_seconds=3600.0, on_tick=on_tick)
""")


def test_recover_of_a_file_left_by_a_sigkilled_writer(tmp_path):
    path = tmp_path / "killed.mcap"
    root = Path(__file__).resolve().parents[3]
    child = subprocess.Popen([PYTHON, "-c", _KILLED_WRITER, str(path)], stdout=subprocess.PIPE, text=True,
                             cwd=root)
    try:
        for line in child.stdout:
            if int(line) >= 400:   # 40 simulated seconds: about 1700 messages written
                break
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    with pytest.raises(Exception):
        make_reader(open(path, "rb")).get_summary()
    readable = read_quietly(path)
    fixed = tmp_path / "fixed.mcap"
    result = recover(path, fixed)
    assert not result.was_complete and result.messages == len(readable) > 1500
    recovered = indexed_messages(fixed)
    assert [(t, log, data) for t, log, data, _ in recovered] == readable
    ticks = [wire.decode(data).tick for topic, _, data, _ in recovered if topic == "vc/robot/r0/obs"]
    assert ticks == list(range(len(ticks)))   # a prefix of the run, nothing skipped


# ---------------------------------------------------------------- analyze
def test_analyze_of_a_cut_file_warns_in_one_line_then_summarises(cut):
    result = vchain("analyze", cut)
    assert result.returncode == 0, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vchain analyze: warning: ") and "truncated" in lines[0]
    assert "simulated time:" in result.stdout and "robots: r0, r1" in result.stdout


# ---------------------------------------------------------------- not recordings
@pytest.fixture(scope="module")
def bad_files(tmp_path_factory) -> dict[str, tuple[Path, str]]:
    folder = tmp_path_factory.mktemp("bad")
    (folder / "empty.mcap").write_bytes(b"")
    (folder / "text.mcap").write_text("hello, not MCAP\n")
    (folder / "magic.mcap").write_bytes(b"\x89MCAP0\r\n")
    with open(folder / "other.mcap", "wb") as stream:   # a valid MCAP file from another program
        writer = Writer(stream)
        writer.start(library="someone else")
        channel = writer.register_channel("/chatter", "json", writer.register_schema("x", "jsonschema", b"{}"))
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()
    return {"empty": (folder / "empty.mcap", "empty"), "text": (folder / "text.mcap", "not an MCAP file"),
            "magic": (folder / "magic.mcap", "no header"),
            "other": (folder / "other.mcap", "not a vchain recording"),
            "missing": (folder / "missing.mcap", "No such file")}


@pytest.mark.parametrize("kind", ["empty", "text", "magic", "other", "missing"])
@pytest.mark.parametrize("command", ["info", "analyze", "recover"])
def test_what_is_not_a_recording_is_refused_in_one_line(bad_files, kind, command, tmp_path):
    path, fragment = bad_files[kind]
    extra = ["-o", tmp_path / "out.mcap"] if command == "recover" else []
    assert_one_line_error(vchain(command, path, *extra), fragment, str(path))
    assert not (tmp_path / "out.mcap").exists()


# ---------------------------------------------------------------- one reader for info, render and analyze
def test_info_render_and_analyze_read_the_run_through_one_reader(run, cut):
    from tests.tools.recordings import load_for_render as load
    from tools.recording.reader import read_run

    record = read_run(run[0], states=True)
    info = inspect(run[0])
    assert record.robots == info.robots == ["r0", "r1"]
    assert (record.joins, record.removals, record.seed, record.finished) == (
        info.joins, info.removals, info.seed, info.finished)
    data = load(run[0])
    assert data.events == record.events and sorted(data.tracks) == record.robots
    assert data.scenario_recorded and record.config is not None and record.rejected == 0
    assert len(record.states) == run[1]["vc/world/state"]
    assert len(record.statuses) == run[1]["vc/robot/r0/status"] + run[1]["vc/robot/r1/status"]
    # A cut file through the scanning path of info gives what the reader reads up to the break.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)
        partial = read_run(cut)
    assert inspect(cut).joins == partial.joins and partial.events == record.events[:len(partial.events)]


def test_analyze_json_counts_every_completed_traversal_of_every_robot(run):
    result = vchain("analyze", "--json", run[0])
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    arrivals = sum(out["pickups"].values()) + sum(out["deliveries"].values())
    interference = out["interference"]
    assert set(interference) <= {"1", "2"} and interference
    # each arrival ends one traversal that began at a decision, so traversals = arrivals
    assert sum(c["traversals"] for c in interference.values()) == arrivals
    for cell in interference.values():
        assert cell["per_traversal"] == pytest.approx(cell["avoidances"] / cell["traversals"])
    assert out["chains"]["min_stay"] == 3 and out["chains"]["disruptions"] == []
    text = vchain("analyze", run[0]).stdout
    assert "avoidances per traversal" in text and "2 robots joined at 0.0 s: r0, r1" in text
    assert "no breakdown, later join or value change" in text


def test_bad_analyze_options_exit_2_in_one_line(run):
    assert_one_line_error(vchain("analyze", run[0], "--start", "30", "--end", "10"), "--end 10 must come after")
    assert_one_line_error(vchain("analyze", run[0], "--min-stay", "0"), "--min-stay")
    assert_one_line_error(vchain("analyze", run[0], "--chain-window", "-5"), "--chain-window")
