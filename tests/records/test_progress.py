"""``sdfrecon.records.progress``: a bar written to a log (not a terminal) writes whole lines, one
per tenth of its total, and none of tqdm's carriage-return refreshes; a terminal keeps tqdm."""
from __future__ import annotations

import io

from tqdm import tqdm

from sdfrecon.records.progress import LineProgress, is_terminal, progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_a_line_per_tenth_and_no_carriage_returns():
    log = io.StringIO()
    bar = progress(total=1000, desc="fit", unit="step", file=log, mininterval=0)
    assert isinstance(bar, LineProgress)
    for i in range(1000):
        bar.update(1)
        if i % 100 == 0:
            bar.set_postfix(loss=f"{1.0 / (i + 1):.3f}")
    bar.close()
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert 10 <= len(lines) <= 13, lines  # 0%, 10%, …, 100% (and the close)
    assert all(line.startswith("fit") for line in lines), lines
    assert "1000/1000" in lines[-1]
    # an iterable bar that stops early (a time budget) still ends with its last count
    log2 = io.StringIO()
    for k in progress(range(50), desc="frames", file=log2, mininterval=0):
        if k == 20:
            break
    assert "\r" not in log2.getvalue()
    assert len(log2.getvalue().splitlines()) <= 7  # 0%, 10%, …, 40%, and the close


def test_a_terminal_keeps_the_live_bar_and_disable_writes_nothing():
    tty = _Tty()
    assert is_terminal(tty) and not is_terminal(io.StringIO())
    bar = progress(total=5, desc="x", file=tty)
    assert type(bar) is tqdm
    bar.close()
    quiet = io.StringIO()
    bar = progress(total=5, desc="x", file=quiet, disable=True)
    bar.update(5)
    bar.close()
    assert quiet.getvalue() == ""
