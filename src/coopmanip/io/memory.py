"""How much memory this process can still allocate (for refusing work that cannot fit, before
allocating it: a run's logs, a results file read whole)."""

from __future__ import annotations

import os
import resource
from pathlib import Path

__all__ = ["available_memory", "gib"]


def gib(n: float) -> str:
    """``n`` bytes in GiB, 3 significant digits."""
    return f"{n / 2**30:.3g} GiB"


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _cgroup_available() -> int | None:
    """What the process's cgroup (v2) still allows: ``memory.max - memory.current``."""
    try:
        rel = Path("/proc/self/cgroup").read_text().strip().split("::", 1)[1]
        root = Path("/sys/fs/cgroup") / rel.lstrip("/")
        limit = (root / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int((root / "memory.current").read_text().strip()))
    except (OSError, ValueError, IndexError):
        return None


def available_memory() -> int | None:
    """Bytes this process can still allocate: the smallest of the kernel's ``MemAvailable``, the
    cgroup's remaining limit and the address-space limit (``RLIMIT_AS``); None if none is known."""
    found = [m for m in (_meminfo_available(), _cgroup_available()) if m is not None]
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        found.append(soft)
    return min(found) if found else None
