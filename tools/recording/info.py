"""What a recording holds, as `vchain info` prints it (the facts come from the reader's inspect)."""
from __future__ import annotations

from tools.recording.reader import RecordingInfo
from tools.recording.recover import RECOVERED_METADATA


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def _seconds(s: float) -> str:
    if s >= 3600:
        return f"{s:.1f} s ({s / 3600:.2f} h)"
    if s >= 120:
        return f"{s:.1f} s ({s / 60:.1f} min)"
    return f"{s:.1f} s"


def truncation_line(info: RecordingInfo) -> str:
    lost = info.size_bytes - info.readable_bytes
    return (f"{info.path} is truncated ({info.truncation}): read {info.messages:,} messages up to byte "
            f"{info.readable_bytes:,} of {info.size_bytes:,}; the last {lost:,} bytes (an unfinished chunk) "
            f"are lost; `vchain recover` writes an indexed copy")


def format_info(info: RecordingInfo) -> str:
    vchain = info.metadata.get("vchain", {})
    if info.complete and info.indexed:
        state = "complete, indexed"
    elif info.complete:
        state = "complete, without index"
    else:
        state = f"TRUNCATED ({info.truncation}), no index"
    lines = [f"recording   {info.path} ({_size(info.size_bytes)}, {state})",
             f"written by  {info.library or '?'} (protocol {vchain.get('protocol_version', '?')}, "
             f"namespace {info.namespace})"]
    if not info.complete:
        lost = info.size_bytes - info.readable_bytes
        lines.append(f"readable    {info.messages:,} messages up to byte {info.readable_bytes:,} of "
                     f"{info.size_bytes:,} ({100 * info.readable_bytes / max(1, info.size_bytes):.1f}%); "
                     f"{lost:,} bytes of an unfinished chunk are lost")
        lines.append("            `vchain recover FILE -o FIXED.mcap` writes an indexed copy of what is readable")
    if info.start_s is None:
        lines.append("simulated   no messages")
    else:
        run = "finished" if info.finished else "no finish event (cut short)"
        seed = f"seed {info.seed}, " if info.seed is not None else ""
        lines.append(f"simulated   {_seconds(info.duration_s)}, from {info.start_s:.1f} s to {info.end_s:.1f} s "
                     f"({seed}{run})")
    if info.wall_seconds is not None:
        lines.append(f"wall time   {info.wall_seconds:.1f} s (the world's last progress report)")
    joined = {robot: t for t, robot in info.joins}
    robots = ", ".join(f"{r} (joined {joined[r]:.1f} s)" if r in joined else r for r in info.robots)
    lines.append(f"robots      {len(info.robots)}: {robots or '-'}")
    for t, robot, reason in info.removals:
        lines.append(f"            {robot} removed at {t:.1f} s ({reason})")
    recovered = info.metadata.get(RECOVERED_METADATA)
    if recovered:
        lines.append(f"recovered   from {recovered.get('source', '?')} ({recovered.get('reason', '?')})")
    lines.append(f"messages    {info.messages:,} on {len(info.channels)} channels")
    if info.channels:
        width = max(len("channel"), *(len(t) for t in info.channels))
        swidth = max(len("schema"), *(len(c.schema) for c in info.channels.values()))
        lines.append("")
        lines.append(f"{'channel':<{width}}  {'schema':<{swidth}}  {'messages':>9}")
        for topic, channel in sorted(info.channels.items()):
            lines.append(f"{topic:<{width}}  {channel.schema or '-':<{swidth}}  {channel.messages:>9,}")
    return "\n".join(lines)
