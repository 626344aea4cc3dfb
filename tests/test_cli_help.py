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


def _subparsers():
    import argparse

    from mjnav.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_option_of_every_command_has_help():
    bare = [
        f"{command} {a.option_strings[0] if a.option_strings else a.dest}"
        for command, parser in _subparsers().items()
        for a in parser._actions
        if not a.help
    ]
    assert not bare, f"options without help: {bare}"


def test_one_meaning_per_worlds_option():
    """``--num-worlds`` counts world instances and ``--worlds`` names world entries, everywhere."""
    for command, parser in _subparsers().items():
        for a in parser._actions:
            if "--num-worlds" in a.option_strings:
                assert a.type is not None and a.nargs is None, command  # a count
            if "--worlds" in a.option_strings and a.help != "==SUPPRESS==":
                assert a.nargs == "+" and "NAME" in a.help, command  # entries


@pytest.mark.parametrize("command", ["eval", "replay", "paper", "demo", "bench"])
def test_the_old_worlds_count_still_works_with_a_note(capsys, command):
    from mjnav.cli.main import build_parser

    extra = {"eval": ["--policy", "x"], "replay": ["--policy", "x", "-o", "r.html"]}
    extra["paper"] = ["known", "--policy", "x"]
    old = build_parser().parse_args([command, *extra.get(command, []), "--worlds", "3"])
    assert old.worlds == 3
    err = capsys.readouterr().err
    assert "note: --worlds is now --num-worlds" in err and "still works" in err
    new = build_parser().parse_args([command, *extra.get(command, []), "--num-worlds", "3"])
    assert new.worlds == 3 and capsys.readouterr().err == ""


@pytest.mark.parametrize("command", ["eval", "paper", "transfer", "demo", "train", "replay"])
def test_tables_say_what_plus_minus_is(capsys, command):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "'m ± h': h is the half-width of the mean's 95 % interval" in out


def test_train_help_says_what_the_bar_shows(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "The progress bar:" in out and "success = the share" in out and "worlds = " in out
