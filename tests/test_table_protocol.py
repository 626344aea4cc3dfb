"""The outcome table states its protocol (issue 31 §3): a run of no more steps than the timeout
cannot time out, so its Timeout reads n/a, and the protocol line says what was counted, as
``paper`` does."""

from __future__ import annotations

import numpy as np

from mjnav.eval.rollout import EvalResult, markdown_table, protocol_line


def _result(steps: int, max_steps: int = 500) -> EvalResult:
    n = 4
    xy = np.zeros((n, 2))
    return EvalResult(
        "swap", 16, 8, steps, 0.25, max_steps, np.array([1, 1, 2, 1], np.int32),
        np.full(n, 10.0), np.full(n, 3.0), xy, xy + 2, np.full(n, 2.5),
    )  # fmt: skip


def test_timeout_is_na_when_no_timeout_can_occur():
    def timeout(steps: int) -> str:
        row = markdown_table([("swap (trained)", _result(steps))]).splitlines()[-1]
        return row.split(" | ")[4]  # the Timeout column

    assert timeout(200) == "n/a (steps 200 < timeout 500)"
    assert timeout(500) == "n/a (steps 500 = timeout 500)"
    assert timeout(1200).startswith("0.00 % [0.0, ")


def test_protocol_line_says_what_was_counted():
    line = protocol_line([("swap (trained)", _result(200)), ("swap (scripted)", _result(600))], 0)
    assert line.startswith("Protocol: 8 worlds per row, deterministic actions, seed 0; counted:")
    assert "swap (trained): 200 steps run, timeout 500 (not more than the timeout" in line
    assert "swap (scripted): 600 steps run, timeout 500." in line
