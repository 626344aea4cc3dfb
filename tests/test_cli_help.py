"""``--help`` shows the options' defaults (where they say something)."""

from __future__ import annotations

import pytest

from mjnav.cli import main


def test_help_shows_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "(default: 10)" in out  # --checkpoint-every
    assert "(default: None)" not in out  # an unset option says nothing rather than None
