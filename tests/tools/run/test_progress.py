"""Progress bars: live on a terminal, sparse in a log file."""
from __future__ import annotations

from tests.processes import vchain


def test_progress_into_a_log_file_is_a_few_lines_not_one_per_redraw(tmp_path):
    result = vchain("run", "--transport", "inproc", "--robots", "3", "--sim-seconds", "600", "--no-record",
                    "--out", str(tmp_path), check=True)
    redraws = [line for line in result.stderr.replace("\r", "\n").splitlines() if line.startswith("simulating")]
    assert 1 <= len(redraws) <= 3, redraws      # 12,000 ticks; a redraw every 50 would be 240
    assert "600/600" in redraws[-1]
