"""Typed input errors that name the file, the field and the fix.

Library code raises :class:`InputError`; the CLI turns it into a one-line message and a
non-zero exit. Nothing here prints.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pydantic import ValidationError


# Pydantic's messages for an unknown key, in the words of our other input errors.
_FRIENDLY = {
    "unexpected_keyword_argument": "unknown key",
    "extra_forbidden": "unknown key",
}


# Location parts pydantic gives the branches of a union of plain types.
_BRANCH_NAMES = frozenset({"str", "int", "float", "bool", "none", "list", "tuple", "dict"})


def _is_union_branch(part: str) -> bool:
    return "[" in part or part in _BRANCH_NAMES


class InputError(ValueError):
    """Bad input: a file, a field or a value that cannot be used.

    Args:
        problem: What is wrong, in one sentence.
        source: The file (or other named source) the bad value came from, if any.
        field: The field inside that source, dotted for nesting (``obstacles.3.size``).
        hint: What to do about it.
    """

    def __init__(
        self,
        problem: str,
        *,
        source: str | Path | None = None,
        field: str | None = None,
        hint: str | None = None,
    ) -> None:
        self.problem = problem
        self.source = None if source is None else str(source)
        self.field = field
        self.hint = hint
        super().__init__(self._message())

    def _message(self) -> str:
        where = ": ".join(
            part
            for part in (self.source, None if self.field is None else f"field '{self.field}'")
            if part
        )
        text = f"{where}: {self.problem}" if where else self.problem
        return f"{text} ({self.hint})" if self.hint else text

    def within(self, source: str | Path) -> InputError:
        """Return the same error attributed to ``source`` (when it had none)."""
        if self.source is not None:
            return self
        return InputError(self.problem, source=source, field=self.field, hint=self.hint)

    @classmethod
    def from_validation(
        cls,
        exc: ValidationError,
        source: str | Path | None = None,
        show_input: bool = True,
        prefix: str = "",
    ) -> InputError:
        """The first error of a pydantic validation, with its dotted location as the field.

        Args:
            exc: The validation error.
            source: The file validated, if any.
            show_input: Quote the offending value in the problem.
            prefix: Dotted path of the validated object inside its document (``lidar``).
        """
        err = exc.errors()[0]
        # A union's errors name the branch tried (``tuple[int, ...]``, ``str``) in the
        # location: not a field, so left out.
        parts = [p for p in err["loc"] if not (isinstance(p, str) and _is_union_branch(p))]
        loc = ".".join(str(p) for p in (*filter(None, prefix.split(".")), *parts))
        loc = loc or "(document)"
        msg = _FRIENDLY.get(err["type"], err["msg"])
        if err["type"] == "value_error":  # a validator's own message, without "Value error, "
            msg = str(err["ctx"]["error"])
        problem = f"{msg} (got {err.get('input')!r})"[:300] if show_input else msg
        return cls(problem, source=source, field=loc)
