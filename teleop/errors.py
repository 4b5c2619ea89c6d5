"""The errors of the input side, one home below the parsers, the sources and the recorder.

The parsers (`teleop.leap`, `teleop.joint_stream`) and the sources that wrap them raise the same
SourceError; it lives here, not in `teleop.sources` (whose package imports every source, and so the
parsers), so that neither side has to import the other lazily or by module to break a circle. The
recorder's parts (settings, feed, session, loop) raise RecordError, from here for the same reason.
"""

from __future__ import annotations

from pathlib import Path


class SourceError(ValueError):
    """Bad input from a source: the message says what and where, in one line."""


class RecordError(ValueError):
    """A recording that cannot go on (bad settings, bad source data); one line, says what and where."""


def read_text_file(path) -> str:
    """A source file's text; a missing or unreadable file is a one-line SourceError naming it."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SourceError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SourceError(f"{path}: cannot read ({exc})") from None
