"""The Dask client of sweeps and tunings: a local cluster bound to this machine, or a scheduler
given by address, each refused in one line before any work when it cannot serve.

* ``--workers``: a whole number from 1 to :data:`MAX_WORKERS` (0 workers would wait forever).
* ``--scheduler``: ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (``HOST:PORT`` means ``tcp://``);
  a malformed address, an unknown host, a refused connection or a silent port are refused
  within :data:`CONNECT_TIMEOUT` s; a port that accepts the connection but does not speak
  Dask's protocol (an HTTP server) within :data:`HANDSHAKE_TIMEOUT` s; a scheduler without a
  worker after :data:`WORKER_TIMEOUT` s.
* Security (SECURITY.md, docs/sweeps.md): Dask workers unpickle what they are sent, so whoever
  reaches the scheduler runs code on them. The local cluster listens on loopback only
  (``127.0.0.1``, dashboard too); :func:`scheduler_warnings` says when an address is neither on
  this machine nor TLS.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import re
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from ..errors import InputError

__all__ = [
    "MAX_WORKERS",
    "CONNECT_TIMEOUT",
    "HANDSHAKE_TIMEOUT",
    "WORKER_TIMEOUT",
    "SchedulerAddress",
    "check_workers",
    "parse_scheduler",
    "check_scheduler",
    "scheduler_warnings",
    "dask_client",
]

log = logging.getLogger(__name__)

#: The most local worker processes (``--workers``): beyond, the cluster's start alone takes minutes.
MAX_WORKERS = max(64, 4 * (os.cpu_count() or 1))
#: Seconds to open a TCP connection to a scheduler (a refused one fails at once).
CONNECT_TIMEOUT = 5.0
#: Seconds for the scheduler to answer Dask's handshake (an HTTP server never does).
HANDSHAKE_TIMEOUT = 10.0
#: Seconds to wait for a scheduler's first worker.
WORKER_TIMEOUT = 60.0
_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(?P<port>\d{1,5})$")


@dataclass(frozen=True)
class SchedulerAddress:
    """A parsed ``--scheduler``: ``scheme`` (``tcp`` or ``tls``), ``host``, ``port``."""

    scheme: str
    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"

    @property
    def loopback(self) -> bool:
        """Whether the address is this machine's loopback (``localhost``, ``127.x``, ``::1``)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False


def check_workers(workers: Any) -> int:
    """``--workers`` as an int in 1 .. :data:`MAX_WORKERS`, or InputError."""
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
        raise InputError(
            f"--workers {workers}: give a whole number of worker processes from 1 to {MAX_WORKERS} "
            "(one per core is the most that helps)"
        )
    return workers


def parse_scheduler(address: str) -> SchedulerAddress:
    """The ``--scheduler`` address, or InputError naming the expected form."""
    m = _ADDRESS.match(address.strip())
    scheme = (m.group("scheme") or "tcp") if m else ""
    if m is None or scheme not in ("tcp", "tls") or not 1 <= int(m.group("port")) <= 65535:
        raise InputError(
            f"--scheduler {address}: give a Dask scheduler's address, tcp://HOST:PORT or tls://HOST:PORT "
            "(e.g. tcp://127.0.0.1:8786, what `dask scheduler` prints)"
        )
    return SchedulerAddress(scheme, m.group("host").strip("[]"), int(m.group("port")))


def check_scheduler(address: str) -> SchedulerAddress:
    """Parse ``address`` and open (and close) a TCP connection to it within :data:`CONNECT_TIMEOUT`
    s; InputError naming the cause (unknown host, refused, no answer) otherwise."""
    a = parse_scheduler(address)
    try:
        with socket.create_connection((a.host, a.port), timeout=CONNECT_TIMEOUT):
            pass
    except socket.gaierror as e:
        raise InputError(f"--scheduler {address}: unknown host {a.host!r} ({e.strerror}); check the address") from None
    except ConnectionRefusedError:
        raise InputError(
            f"--scheduler {address}: connection refused (nothing listens on port {a.port} of {a.host}); start a "
            f"scheduler there (`dask scheduler --port {a.port}`) or check the address"
        ) from None
    except (TimeoutError, OSError) as e:
        why = "no answer" if isinstance(e, TimeoutError) else (e.strerror or type(e).__name__)
        raise InputError(
            f"--scheduler {address}: cannot connect within {CONNECT_TIMEOUT:g} s ({why}); check the address and "
            "the firewall"
        ) from None
    return a


def scheduler_warnings(address: str | None) -> list[str]:
    """What to tell a user about ``--scheduler address`` (none for the local cluster): a scheduler
    neither on this machine nor behind TLS lets anyone on the network run code on the workers."""
    if address is None:
        return []
    a = parse_scheduler(address)
    if a.scheme == "tls" or a.loopback:
        return []
    return [
        f"--scheduler {a}: not on this machine and not TLS: whoever can reach {a.host}:{a.port} can run code on "
        "the workers (they unpickle what they are sent) and read the runs; use a tls:// scheduler with "
        "certificates on a trusted network (docs/sweeps.md, SECURITY.md)"
    ]


def _local_cluster(workers: int):
    """A LocalCluster of single-threaded worker processes on loopback that ignore SIGINT.

    A terminal's Ctrl-C reaches the whole process group: the workers would each print a
    KeyboardInterrupt traceback while this process ends the sweep and keeps its rows. Their
    processes inherit an ignored SIGINT (Python installs its handler only over the default
    one; a signal mask, by contrast, does not reach them: tried), so SIGINT is ignored while
    they start (a Ctrl-C in those ~2 s is lost; SIGTERM is not, and ends the start). Any free
    dashboard port: two sweeps at once must not fight over 8787. The worker processes end when
    this process does (their nanny watches it; tested with SIGKILL).
    """
    import signal
    import threading

    from distributed import LocalCluster

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
        )
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


def _handshake(a: SchedulerAddress) -> None:
    """Dask's handshake with the scheduler at ``a``, bounded by :data:`HANDSHAKE_TIMEOUT` (Dask's own
    connect bounds the TCP part only: its handshake read waits forever on a server that answers
    something else, e.g. HTTP). The TLS settings are Dask's configuration's (``distributed.comm.tls``)."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    async def probe() -> None:
        args = Security().get_connection_args("client")
        comm = await asyncio.wait_for(connect(str(a), timeout=CONNECT_TIMEOUT, **args), HANDSHAKE_TIMEOUT)
        await comm.close()

    asyncio.run(probe())


def _remote_client(address: str):
    from distributed import Client

    a = check_scheduler(address)
    try:
        _handshake(a)
        client = Client(str(a), timeout=HANDSHAKE_TIMEOUT)
    except Exception as e:  # time-outs, and whatever another server's bytes decode to as Dask's frames
        raise InputError(
            f"--scheduler {address}: no Dask scheduler answered there within {HANDSHAKE_TIMEOUT:g} s "
            f"({type(e).__name__}); is it a Dask scheduler (`dask scheduler` prints its address)?"
        ) from None
    try:
        client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
    except (TimeoutError, OSError):
        client.close()
        raise InputError(
            f"--scheduler {address}: the scheduler has no worker after {WORKER_TIMEOUT:g} s; start some "
            f"(`dask worker {a}` on each machine)"
        ) from None
    return client


@contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None, client: Any = None) -> Iterator[Any]:
    """A Dask ``distributed.Client``: ``client`` itself when given (left open), else one on the
    scheduler at ``scheduler`` (:func:`check_scheduler`, then Dask's handshake and a first
    worker), or on a local loopback cluster of ``workers`` single-threaded processes (closed on
    exit); bad options are InputErrors before anything starts."""
    from distributed import Client

    if client is not None:
        yield client
        return
    if scheduler is None:
        check_workers(workers)
        cluster = _local_cluster(workers)
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close(timeout=5)
            raise
    else:
        cluster, client = None, _remote_client(scheduler)
    log.info("Dask dashboard: %s", client.dashboard_link)
    try:
        yield client
    except BaseException:  # an interrupt, or an error: the runs in flight are abandoned
        _close(client, cluster, abandon=True)
        raise
    _close(client, cluster)


def _close(client: Any, cluster: Any, abandon: bool = False) -> None:
    """Close the client and the local cluster quickly: the cluster is given a few seconds to stop
    its workers, then a worker process still there (running a long simulation) is killed;
    ``abandon`` (an interrupt): the worker processes are killed first, their runs are not wanted."""
    import signal

    def kill(pids: list[int]) -> None:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    try:
        if client is not None:
            client.close(timeout=5)
    except Exception as e:  # (closing after an interrupt: Dask's own time-outs)
        log.info("closing the Dask client: %s", e)
    if cluster is None:
        return
    procs = [getattr(w, "process", None) for w in list(getattr(cluster, "workers", {}).values())]
    pids = [p.pid for p in procs if p is not None and getattr(p, "pid", None)]
    if abandon:
        kill(pids)
    try:
        cluster.close(timeout=3)
    except Exception as e:
        log.info("closing the local Dask cluster: %s", e)
    kill(pids)
