"""A resumed run's recording in segments: run.mcap, then run.1.mcap, run.2.mcap..., each from the tick its world
went on from a checkpoint, listed in segments.json beside them.

Read as one run (segment_parts), each segment holds until the next one's checkpoint stamp: what the killed
processes published after their checkpoint was published again, the same, by the resumed ones.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

FIRST = "run.mcap"
LIST = "segments.json"


@dataclass(frozen=True)
class Segment:
    file: str               # beside run.mcap
    from_stamp_ns: int      # the checkpoint's: messages at or before it are the previous segment's
    from_tick: int
    logs: str               # the resumed processes' logs, under the run directory

    def log_dir(self, run_dir: Path) -> Path:
        return Path(run_dir) / self.logs


class SegmentsError(ValueError):
    """A segments.json that is not the list this module writes."""


def listed(run_dir: Path) -> list[Segment]:
    path = Path(run_dir) / LIST
    if not path.is_file():
        return []
    try:
        return [Segment(**entry) for entry in json.loads(path.read_text())]
    except (ValueError, TypeError) as exc:   # not JSON, not a list of objects, other fields
        raise SegmentsError(f"{path}: not a list of recording segments ({exc})") from None


def add_next(run_dir: Path, from_tick: int, from_stamp_ns: int) -> Segment:
    """The next segment of the run in run_dir, listed before anything is written to it (so that a run killed
    again is still read whole)."""
    known = listed(run_dir)
    n = len(known) + 1
    segment = Segment(f"run.{n}.mcap", from_stamp_ns, from_tick, f"logs/resume-{n}")
    segment.log_dir(run_dir).mkdir(parents=True, exist_ok=True)
    tmp = Path(run_dir) / (LIST + ".tmp")
    tmp.write_text(json.dumps([asdict(s) for s in [*known, segment]], indent=1))
    os.replace(tmp, Path(run_dir) / LIST)
    return segment


def segment_parts(recording: Path) -> list[tuple[Path, int | None, int | None]]:
    """(file, after_stamp_ns, until_stamp_ns) for each segment of the run whose first file is `recording`: a
    message belongs to the run if after < its stamp <= until (None: no bound). A file that is not a run's
    first segment, or a run never resumed, is one part."""
    recording = Path(recording)
    segments = listed(recording.parent) if recording.name == FIRST else []
    if not segments:
        return [(recording, None, None)]
    starts: list[int | None] = [None] + [s.from_stamp_ns for s in segments]
    files = [recording] + [recording.parent / s.file for s in segments]
    parts: list[tuple[Path, int | None, int | None]] = []
    for i, (file, after) in enumerate(zip(files, starts)):
        later = [start for start in starts[i + 1:] if start is not None]
        until = min(later) if later else None   # a resume may go back before the one before it
        if file.is_file() and (after is None or until is None or after < until):
            parts.append((file, after, until))
    return parts

