"""The one error hierarchy of vtr.

Every failure a user can cause (bad input, a missing file, a map of the wrong version) raises a
subclass of :class:`VtrError` whose message names the file and says how to fix it. The CLI maps
these to exit code 1 in one place (``vtr_cli.cli``); nothing else catches them.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_DEGRADED = 3
MAX_QUOTED_CHARS = 80  # a value from a file quoted in an error: enough to recognise it


def quoted(value: object) -> str:
    """``repr(value)`` cut to :data:`MAX_QUOTED_CHARS` for a one-line error (a crafted file's
    value may be megabytes long)."""
    text = repr(value)
    return text if len(text) <= MAX_QUOTED_CHARS else text[:MAX_QUOTED_CHARS - 3] + "..."


MAX_LISTED = 20  # names an error lists before "... and N more": enough to recognise the set


def listed(names, limit: int = MAX_LISTED) -> str:
    """``names`` joined by commas for a one-line message, cut after ``limit`` with how many more
    there are (a crafted log may have 20,000 topics)."""
    names = [str(n) for n in names]
    head = ", ".join(names[:limit])
    return head if len(names) <= limit else f"{head}, ... and {len(names) - limit} more"


def one_line(text: str) -> str:
    """``text`` with every control character (a newline, ESC, ...) written as its escape, so a
    name from a file can neither split vtr's one line nor forge another or move the cursor."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in text)


class VtrError(Exception):
    """Base of all errors vtr raises on purpose; the message is shown to the user as one line."""

    exit_code = EXIT_ERROR


class ScenarioError(VtrError):
    """A simulator scenario file is missing, malformed or has impossible values."""


class MapFormatError(VtrError):
    """A map folder is not a vtr map, is damaged, or is of a format version this vtr cannot read."""


class IlcMemoryError(VtrError):
    """An ILC memory file is damaged, of an unknown version, or belongs to another map."""


class TrialError(VtrError):
    """A trial number breaks the numbering rules (gap, or overwrite without --force)."""


class LockError(VtrError):
    """Another vtr process holds the map's lock."""


class OutputExistsError(VtrError):
    """A result would overwrite existing files and --force was not given."""


class LogError(VtrError):
    """A sensor log cannot be read."""


class CalibrationError(VtrError):
    """Camera calibration is missing or implausible."""


class LocalizationError(VtrError):
    """Localization against the map failed beyond what the run can tolerate."""


class LimitError(LogError):
    """An input exceeds a size limit no real sensor reaches (a crafted or damaged file); never
    skipped as a corrupt message, since reading on would only meet the next one."""


class HookError(VtrError):
    """A library vtr reads logs with lacks what vtr's size budget replaces in it (another
    version): reading would go past the budget unseen, so it is refused."""
