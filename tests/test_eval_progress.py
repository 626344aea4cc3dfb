"""Progress lines: the first unit (the compile) is timed apart from the ETA."""

from __future__ import annotations

from mjnav.eval.progress import Progress


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_eta_excludes_the_first_unit():
    clock, lines = FakeClock(), []
    bar = Progress(10, "rows", "paper", lines.append, every_s=0.0, clock=clock)
    clock.t = 100.0  # the first row compiles: 100 s
    bar.update(1)
    assert "1/10 rows" in lines[-1] and "compile included" in lines[-1] and "ETA" not in lines[-1]
    clock.t = 102.0  # then 2 s a row: 8 rows left after the second -> 16 s (not 8 x 51 s)
    bar.update(2)
    assert "ETA 16 s" in lines[-1]
    clock.t = 118.0
    bar.update(10)
    assert "10/10 rows" in lines[-1] and "ETA" not in lines[-1]


def test_lines_are_rate_limited_and_silent_without_emit():
    clock, lines = FakeClock(), []
    bar = Progress(100, "episodes", "eval", lines.append, every_s=5.0, clock=clock)
    for i in range(1, 50):
        clock.t = i * 0.1
        bar.update(i)
    assert len(lines) == 1  # the first only: 4.9 s have passed since
    clock.t = 20.0
    bar.update(60, final=True)  # stopped early (step limit): a last line all the same
    assert len(lines) == 2 and "60/100 episodes" in lines[-1]
    assert Progress(3, "x", "y", None).update(1) is not None  # the line, though nothing printed


def test_a_target_count_says_what_was_collected_and_what_the_target_is():
    # Episodes come in whole chunks, so the count passes the target: never print "260/200".
    clock, lines = FakeClock(), []
    bar = Progress(200, "agent-episodes", "swap", lines.append, clock=clock, at_least=True)
    clock.t = 40.0
    bar.update(120)
    assert "120 agent-episodes collected, target at least 200" in lines[-1]
    clock.t = 43.0
    bar.update(260)
    assert "260 agent-episodes collected, target at least 200" in lines[-1]
    assert "260/200" not in lines[-1] and "ETA" not in lines[-1]
