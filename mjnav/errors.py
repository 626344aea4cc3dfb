"""User-facing errors. The CLI prints these as one clear line and exits non-zero, without a traceback."""

from __future__ import annotations

from collections.abc import Iterable


class MjnavError(Exception):
    """Base class of every error that is the user's input, not a bug."""


class WorldError(MjnavError):
    """A world file or world description is invalid; names the file, the field and the problem.

    ``field`` is the field as the user wrote it (``nodes[3]``, ``resolution``), or ``""`` where the
    problem is the file or the name as a whole (``atlantis: unknown world ...``).
    """

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source, self.field, self.message = source, field, message
        super().__init__(f"{source}: {field}: {message}" if field else f"{source}: {message}")


# Keys whose messages begin with the path the user named (``--out``, ``-o``): the key is no word of
# theirs, so the message is shown alone (``runs/x: already holds a run ...``, not ``config out: ...``).
PATH_KEYS = ("out",)


class ConfigError(MjnavError):
    """An invalid configuration value; names the key and the value (a path key: the path)."""

    def __init__(self, key: str, message: str) -> None:
        self.key, self.message = key, message
        super().__init__(message if key in PATH_KEYS else f"config {key}: {message}")


def plural(count: int, word: str, words: str | None = None) -> str:
    """``"1 world"``, ``"2 worlds"``: a count with its noun in the right number, for messages.

    Args:
      count: the number.
      word: the singular noun.
      words: the plural noun where it is not ``word + "s"``.
    """
    return f"{count} {word if count == 1 else (words or word + 's')}"


def did_you_mean(word: object, choices: Iterable[str]) -> str:
    """``"; did you mean 'smoke'?"`` where one of ``choices`` is close to ``word`` (as world names
    are suggested), else ``""``: the end of a message that lists what an option accepts."""
    import difflib

    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""
