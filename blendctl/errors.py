"""One exception family for everything a user can get wrong or a run can hit.

The CLI turns any :class:`BlendctlError` into a one-paragraph message and exit code 2;
nothing in this family should ever reach the user as a traceback.
"""

from __future__ import annotations


class BlendctlError(Exception):
    """Base of every error blendctl raises on purpose."""


class RecipeError(BlendctlError):
    """A recipe file cannot be read or does not validate.

    Args:
        path: File the problem is in.
        problems: One ``(field_path, message)`` pair per problem; ``field_path`` is dotted
            (``bos.2.gains.stiffness``) or ``"<file>"`` / ``"line N"`` for whole-file problems.
    """

    def __init__(self, path: str, problems: list[tuple[str, str]]) -> None:
        self.path = path
        self.problems = problems
        lines = [f"{path}: invalid recipe"]
        lines += [f"  {where}: {what}" for where, what in problems]
        super().__init__("\n".join(lines))


class LogError(BlendctlError):
    """A run log cannot be read (missing, truncated, not MCAP, or not a blendctl log)."""


class ModelError(BlendctlError):
    """A robot, scene or learned model cannot be built or loaded."""


def printable(text: str) -> str:
    """``text`` safe to print on a terminal: each control character, line separator or
    bidirectional override (ESC, U+202E, ...) written as its escape (``\\x1b``, ``\\u202e``).

    Line breaks and tabs stay: a message may have several lines. User text (a recipe's values,
    a file name, a log's metadata) reaches the terminal only through this.
    """
    if text.isprintable() or all(c.isprintable() or c in "\n\t" for c in text):
        return text
    return "".join(c if c.isprintable() or c in "\n\t" else ascii(c)[1:-1] for c in text)
