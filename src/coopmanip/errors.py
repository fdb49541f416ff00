"""The one root of user errors: :class:`InputError` (exit status 2 in the CLI).

Every error a user can cause by what they ask for (a scenario field, a robot
name, a grasp that breaks the centroid condition, an unreachable pose, an
output folder) derives from :class:`InputError`. Each of its problems is one
line naming the field and the fix; an error may carry several (a scenario
file with four mistakes has four), and the CLI prints every one. Anything
else that escapes is a bug: the CLI shows it as "internal error" (exit
status 3) and its traceback with ``-v``.
"""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad user input: one or more problems, each one line naming the field and the fix.

    ``InputError("arms[0].robot: ...")`` is one problem; ``InputError(p1, p2, ...)``
    several, kept as the exception's ``args`` (so they survive pickling, e.g. from a
    Dask worker). ``str(e)`` joins them with newlines. A ``ValueError`` so that code
    catching the wider class keeps working; the CLI catches only this class.
    """

    def __init__(self, *problems: str):
        super().__init__(*problems)

    @property
    def problems(self) -> list[str]:
        """One line per problem; a problem quoting another library's multi-line text keeps its first line."""
        lines = [str(p).strip().splitlines() for p in self.args]
        return [ln[0] for ln in lines if ln] or [type(self).__name__]

    def __str__(self) -> str:
        return "\n".join(str(p) for p in self.args)
