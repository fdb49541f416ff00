"""Child processes that die with their parent: the workers of ``reproduce`` (a process pool) and
of sweeps and tunings (Dask's, which already end when their nanny's process is gone).

A forked pool worker outlives a parent killed by SIGKILL: it would go on writing into a
staging folder nobody will commit. :func:`die_with_parent` (the pool's initializer) asks the
Linux kernel to send it SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``); the output
locks a fork inherits are closed at the fork (:mod:`coopmanip.io.outputs`), so a worker never
holds its parent's folder either.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys

__all__ = ["die_with_parent", "PR_SET_PDEATHSIG"]

log = logging.getLogger(__name__)

#: ``prctl`` option: the signal the calling process gets when its parent (thread) ends.
PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """In a child of process ``parent``: be killed by SIGKILL when the parent dies (Linux; elsewhere
    nothing is done, with a log line). If the parent is already gone, exit at once."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
                log.warning("prctl(PR_SET_PDEATHSIG) failed: %s", os.strerror(ctypes.get_errno()))
        except (OSError, AttributeError) as e:
            log.warning("prctl(PR_SET_PDEATHSIG) unavailable: %s", e)
    else:
        log.info("worker %d: no parent-death signal on %s", os.getpid(), sys.platform)
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
