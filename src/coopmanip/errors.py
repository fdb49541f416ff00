"""The one root of user errors: :class:`InputError` (exit status 2 in the CLI).

Every error a user can cause by what they ask for (a scenario field, a robot
name, a grasp that breaks the centroid condition, an unreachable pose, an
output folder) derives from :class:`InputError`, and its message is one line
naming the field and the fix. Anything else that escapes is a bug: the CLI
shows it as "internal error" (exit status 3) and its traceback with ``-v``.
"""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad user input; ``str(e)`` is one line naming the field and the fix.

    A ``ValueError`` so that code catching the wider class keeps working;
    the CLI catches only this class.
    """
