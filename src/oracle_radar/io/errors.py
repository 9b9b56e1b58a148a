"""The one error type of the formats: it names the file, the line and the field."""

from __future__ import annotations


class FormatError(ValueError):
    """Malformed input. ``str(err)`` is ``"FILE:LINE: field 'FIELD': REASON"``."""

    def __init__(
        self, reason: str, *, source: str = "<input>", line: int | None = None, field: str = ""
    ) -> None:
        self.reason = reason
        self.source = source
        self.line = line
        self.field = field
        where = source if line is None else f"{source}:{line}"
        what = f" field '{field}':" if field else ""
        super().__init__(f"{where}:{what} {reason}")
