"""Progress of long runs: a bar on a terminal, plain counted lines elsewhere, nothing when quiet."""

import io
import sys

from visnav.experiments.common import Progress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_each_step_is_one_line_with_the_count_and_the_time_left(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    say = Progress("eval test")
    with say.bar(3, "runs") as bar:
        for k in range(3):
            bar.step(f"run {k} done")
    lines = err.getvalue().splitlines()
    assert len(lines) == 3 and lines[0].startswith("[eval test")
    assert "1/3 runs" in lines[0] and "left: run 0 done" in lines[0] and "3/3 runs, 0 s left" in lines[2]


def test_on_a_terminal_a_bar_counts_and_the_steps_print_above_it(monkeypatch):
    err = _Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    say = Progress("eval test")
    with say.bar(2, "runs") as bar:
        bar.step("first")
        say("a message while the bar is open")
        bar.step("second")
    text = err.getvalue()
    assert "2/2" in text and "first" in text and "a message while the bar is open" in text
    say("after the bar")
    assert err.getvalue().rstrip().endswith("after the bar")


def test_quiet_prints_nothing(monkeypatch):
    err = _Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    say = Progress("eval test", enabled=False)
    with say.bar(2, "runs") as bar:
        bar.step("x")
    say("y")
    assert err.getvalue() == ""
