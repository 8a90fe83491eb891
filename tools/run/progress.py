"""Progress bars on stderr: redrawn live on a terminal, a line every half minute when stderr is a log file."""
from __future__ import annotations

import sys

LOG_INTERVAL_SECONDS = 30.0


def progress_bar(**options):
    """A tqdm bar on stderr; `options` are tqdm's (total, desc, unit, ...)."""
    from tqdm import tqdm

    live = sys.stderr.isatty()
    return tqdm(file=sys.stderr, dynamic_ncols=live, mininterval=0.5 if live else LOG_INTERVAL_SECONDS, **options)


def move_to(bar, n: int, postfix: str | None = None) -> None:
    """Set the bar's count (and text); it is redrawn only as often as its interval allows."""
    if postfix is not None:
        bar.set_postfix_str(postfix, refresh=False)
    bar.update(min(bar.total, n) - bar.n)
