"""`vchain render` on real recordings: a PNG of sensible size with the arena, the trajectories and the time per
state; a GIF and an MP4 with a frame per 10 simulated seconds; the trajectories' colours; and one-line refusals."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tools.analysis.render import CIRCUIT_COLOURS

from tests.processes import assert_one_line_error, vchain

from tests.tools.recordings import cut_mid_chunk, load_for_render as load, make_recording


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("render") / "run.mcap"
    make_recording(path, robots=3, sim_seconds=90.0, seed=4)
    return path


def colour_share(image: Image.Image, name: str) -> float:
    """The share of pixels within a small distance of a named matplotlib colour."""
    from matplotlib.colors import to_rgb

    pixels = np.asarray(image.convert("RGB"), dtype=float)
    target = np.array(to_rgb(name)) * 255
    return float((np.abs(pixels - target).sum(axis=2) < 40).mean())


def test_render_writes_a_png_of_the_arena_trajectories_and_states(run, tmp_path):
    output = tmp_path / "run.png"
    result = vchain("render", run, "-o", output)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""   # the recording holds its world config: no note about a default arena
    assert output.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(output) as image:
        assert image.format == "PNG"
        width, height = image.size
        assert 1600 <= width <= 3000 and 700 <= height <= 1400 and 1.6 <= width / height <= 2.8
        assert colour_share(image, CIRCUIT_COLOURS[0]) > 0.001   # circuit 1: beacons, arrows, trajectories
        assert colour_share(image, CIRCUIT_COLOURS[1]) > 0.001
        assert colour_share(image, "white") > 0.3                # not a blot
    assert output.stat().st_size > 50_000


def test_the_data_behind_the_picture(run):
    data = load(run)
    assert data.scenario_recorded and data.scenario.arena.width == 12.0 and len(data.scenario.arena.walls) == 4
    assert sorted(data.tracks) == ["r0", "r1", "r2"]
    for track in data.tracks.values():
        assert len(track.t) == 181 and track.t[0] == 0.0 and track.t[-1] == 90.0   # 2 Hz ground truth
        assert all(0 <= x <= 12 for x in track.x) and all(0 <= y <= 8 for y in track.y)
        assert set(track.circuit) <= {0, 1, 2} and track.circuit[0] == 0


def test_render_animate_writes_a_gif_with_a_frame_per_10_simulated_seconds(run, tmp_path):
    output = tmp_path / "run.gif"
    result = vchain("render", run, "--animate", "-o", output, "--frames-per-minute", "6")
    assert result.returncode == 0, result.stderr
    assert "10 frames" in result.stdout
    with Image.open(output) as image:
        assert image.format == "GIF" and image.n_frames == 10
        assert image.size[0] >= 800


def test_render_of_a_cut_recording_warns_and_draws_what_is_readable(run, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut_mid_chunk(run, cut, 0.5)
    result = vchain("render", cut, "-o", tmp_path / "cut.png")
    assert result.returncode == 0, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vchain render: warning:") and "truncated" in lines[0]
    assert (tmp_path / "cut.png").stat().st_size > 50_000


def test_a_recording_without_world_config_is_drawn_in_the_default_arena_with_a_note(tmp_path):
    path = tmp_path / "old.mcap"
    make_recording(path, robots=2, sim_seconds=20.0, config=False)
    assert not load(path).scenario_recorded
    result = vchain("render", path, "-o", tmp_path / "old.png")
    assert result.returncode == 0 and "default arena" in result.stderr


def test_bad_render_requests_exit_2_in_one_line(run, tmp_path):
    (tmp_path / "text.mcap").write_text("not mcap")
    assert_one_line_error(vchain("render", tmp_path / "text.mcap"), "not an MCAP file")
    assert_one_line_error(vchain("render", tmp_path / "none.mcap"), "No such file")
    assert_one_line_error(vchain("render", run, "--animate", "-o", tmp_path / "x.png"), "GIF")
    assert_one_line_error(vchain("render", run, "-o", tmp_path / "x.jpg"), ".png")
    assert_one_line_error(vchain("render", run, "-o", tmp_path / "no" / "x.png"), "no such directory")


def test_render_animate_writes_an_mp4_of_h264_frames(run, tmp_path):
    import imageio_ffmpeg

    from tools.analysis.render import render_animation

    output = tmp_path / "run.mp4"
    frames = render_animation(load(run), output, frames_per_minute=6)
    assert frames == 10 and output.read_bytes()[4:8] == b"ftyp"   # an MP4 container
    assert imageio_ffmpeg.count_frames_and_secs(str(output))[0] == 10


def test_the_picture_is_a_palette_png_under_300_kb(run, tmp_path):
    from tools.analysis.render import render_picture

    output = tmp_path / "run.png"
    render_picture(load(run), output)
    with Image.open(output) as image:
        assert image.mode == "P" and image.size == (2100, 980)
    assert 50_000 < output.stat().st_size < 300_000


def test_tracks_take_the_circuit_of_the_last_target_at_each_pose():
    from tools.analysis.render import tracks_of
    from tools.analysis.run_record import RunRecord
    from world.protocol import ArrivalEvent, JoinEvent, RemovalEvent, WorldState

    S = 1_000_000_000

    def state(t: float, x: float) -> WorldState:
        return WorldState(int(t * S), int(t * 10), ("r0",), ((x, 1.0, 0.0),), (False,), (0,), (17.0, 14.0))

    record = RunRecord(events=[JoinEvent(0, "r0", (0.5, 1.0, 0.0)), ArrivalEvent(1 * S, "r0", 2, 2, False, 14.0),
                               ArrivalEvent(2 * S, "r0", 1, 1, True, 17.0), RemovalEvent(3 * S, "r0", "killed")],
                       states=[state(t, t) for t in (0.5, 1.0, 1.5, 2.5, 3.5)])
    track = tracks_of(record)["r0"]
    assert track.t == [0.0, 0.5, 1.0, 1.5, 2.5, 3.5] and track.x[0] == 0.5
    assert track.circuit == [0, 0, 2, 2, 1, 0]   # an arrival colours the pose at its own tick
