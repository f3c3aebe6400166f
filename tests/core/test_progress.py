"""Progress output: whole lines when not on a terminal (a log file stays readable)."""

import io

from flowplan.core.progress import LineProgress, progress


def test_progress_off_a_terminal_prints_a_line_per_tenth_and_no_carriage_returns():
    buf = io.StringIO()
    bar = progress(200, "train", "step", file=buf)
    assert isinstance(bar, LineProgress)
    for _ in range(200):
        bar.update(1)
    bar.set_postfix(loss="0.123")
    bar.close()
    text = buf.getvalue()
    assert "\r" not in text
    lines = text.strip().splitlines()
    assert len(lines) == 10 and lines[0].startswith("train:  10% 20/200 step") and "100% 200/200" in lines[-1]


def test_resumed_and_unfinished_bars():
    buf = io.StringIO()
    bar = progress(10, "eval", initial=5, file=buf)
    bar.update(1)
    bar.close()  # closed early: one last line says where it stopped
    lines = buf.getvalue().strip().splitlines()
    assert lines == [lines[0]] and "60% 6/10" in lines[0]
    quiet = io.StringIO()
    b = progress(10, "x", disable=True, file=quiet)
    b.update(10)
    b.close()
    assert quiet.getvalue() == ""
