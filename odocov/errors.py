"""Exceptions raised by odocov.

Every error a user can cause (a bad file, an impossible parameter) is an
:class:`OdocovError`; the command line turns it into one line on stderr and
exit code 2. Subclasses exist where a caller would act differently.
"""


class OdocovError(Exception):
    """Root of every error odocov raises on bad input or bad usage."""


class ParamsError(OdocovError):
    """A params file is missing, unreadable, or holds impossible values."""


class LogFormatError(OdocovError):
    """A log cannot be read: unknown format, truncated, or inconsistent content."""


class TopicNotFoundError(LogFormatError):
    """A requested topic (or an auto-detected one) is not in the log."""


class StartError(OdocovError):
    """A run cannot start as asked: the start flags contradict the log or each other, or
    the first reference fix does not know an axis and no flag gives it."""
