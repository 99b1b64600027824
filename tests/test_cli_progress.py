"""Progress of long work: rewritten in place on a terminal, a few lines in a log, with the time left."""

from __future__ import annotations

import io

from flexsim.cli.common import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def started_long_ago(stream) -> Progress:
    progress = Progress(stream=stream)
    progress.start -= 10.0  # 10 s of work already done: past the one-second silence
    return progress


def test_a_log_gets_at_most_five_lines_for_a_run_reported_200_times():
    log = io.StringIO()
    progress = started_long_ago(log)
    for k in range(1, 201):
        progress(k / 200, 0.05 * k)
    progress.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 5  # the first report, then 25, 50, 75 and 100 %
    assert [line.split("%")[0].strip() for line in lines] == ["0.5", "25.0", "50.0", "75.0", "100.0"]
    assert "left" in lines[1] and "left" not in lines[-1]


def test_time_left_is_the_linear_estimate():
    progress = started_long_ago(io.StringIO())
    # 10 s for a quarter: about 30 s left
    assert "about 30 s left" in progress.line(0.25, 1.0)


def test_a_terminal_line_is_rewritten_in_place():
    term = Terminal()
    progress = started_long_ago(term)
    for k in range(1, 11):
        progress(k / 10, float(k))
    progress.close()
    text = term.getvalue()
    assert text.count("\r") == 10 and text.endswith("\n") and text.count("\n") == 1


def test_quiet_and_the_first_second_show_nothing():
    log = io.StringIO()
    Progress(enabled=False, stream=log)(0.5, 1.0)
    Progress(stream=log)(0.5, 1.0)  # just started
    assert log.getvalue() == ""
