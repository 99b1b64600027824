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


class Clock:
    """A stand-in for time.perf_counter, advanced by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_refinement_stages_say_how_long_the_next_one_takes(monkeypatch):
    """The next stage is the last one times 2^p, p measured from the last two stages (time ∝ N^p)."""
    from flexsim.cli import common

    clock = Clock()
    monkeypatch.setattr(common.time, "perf_counter", clock)
    log = io.StringIO()
    progress = common.StageProgress(stream=log)
    for seconds, line in [(2.0, "mesh 8 vs 16 elements: max difference 50.3 noise_std"),
                          (8.0, "mesh 16 vs 32 elements: max difference 6.09 noise_std"),  # p = 2
                          (64.0, "mesh 32 vs 64 elements: max difference 0.391 noise_std"),  # p = 3 (clipped)
                          (30.0, "mesh 64 vs 128 elements: max difference 0.0356 noise_std")]:  # converged
        clock.now += seconds
        progress(line)
    lines = log.getvalue().splitlines()
    assert lines[0].endswith("(next: 16 vs 32 elements, about 8 s)")  # no growth measured yet: p = 2
    assert lines[1].endswith("(next: 32 vs 64 elements, about 32 s)")  # 8 s x 2^2
    assert lines[2].endswith("(next: 64 vs 128 elements, about 9 min)")  # 64 s x 2^3
    assert "next" not in lines[3]  # below the tolerance: no further stage


def test_candidate_fits_say_how_long_the_rest_take(monkeypatch):
    from flexsim.cli import common

    clock = Clock()
    monkeypatch.setattr(common.time, "perf_counter", clock)
    log = io.StringIO()
    progress = common.StageProgress(stream=log)
    clock.now += 5.0
    progress("fit on 0-3 s, judge on 3-4 s; 4 candidates")
    for i in range(1, 5):
        clock.now += 10.0
        progress(f"[{i}/4] candidate {i}: fitted; held-out error 1.0 x noise")
    lines = log.getvalue().splitlines()
    assert lines[1].endswith("(about 30 s left for the candidates)")
    assert lines[3].endswith("(about 10 s left for the candidates)")
    assert "left" not in lines[4]
