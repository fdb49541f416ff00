"""``coopmanip ros2 run SCENARIO --out DIR``: the plant node and one agent process per arm, then cleaned up.

Inside ``run``'s pipeline (:func:`coopmanip.app.run.run`, so bad input is refused before anything
starts and the results are written as ``run`` writes them): once the run is built and checked,
each agent's bundle is exported into a temporary folder (:func:`coopmanip.app.bundles.write_bundle`),
one ``coopmanip ros2 agent`` process is started per arm, and the plant node runs in this process
(:func:`coopmanip.ros2.plant.simulate_plant`), told when an agent's process ends.

Isolation: every process gets ``ROS_DOMAIN_ID`` of a domain this run holds (a free one, locked
with a file in the temporary directory for the whole run, so that two runs on one machine never
share one) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (discovery stays on this machine).
Cleanup: on every exit (done, error, Ctrl-C, SIGTERM) each agent still running gets SIGINT, then
SIGKILL after a grace period, and is waited for; each is also armed to die with this process
(``PR_SET_PDEATHSIG``), so not even a SIGKILL of ``ros2 run`` leaves one behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import random
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

from ..app.build import RunSetup
from ..app.bundles import write_bundle
from ..app.processes import die_with_parent
from ..app.run import RunOutcome, run
from ..errors import InputError
from .plant import PlantOptions, simulate_plant

__all__ = ["AgentProcess", "Ros2Run", "ros2_run", "hold_domain", "DOMAIN_IDS"]

log = logging.getLogger(__name__)

#: Domain ids a run may take (ROS 2's safe range on Linux: 0-101; 0 is everyone's default).
DOMAIN_IDS = range(1, 102)

#: Seconds an agent has to end after SIGINT before SIGKILL.
GRACE_S = 5.0


def _lock_path(domain: int) -> Path:
    return Path(tempfile.gettempdir()) / f"coopmanip-ros2-domain-{domain}.lock"


@contextlib.contextmanager
def hold_domain(domain: int | None = None) -> Iterator[int]:
    """Hold a ROS 2 domain id for the block: ``domain``, or the first free one of :data:`DOMAIN_IDS`
    from a random start. Held by an exclusive ``flock`` (released when the process ends, however)."""
    ids = list(DOMAIN_IDS)
    if domain is not None:
        if domain not in ids:
            raise InputError(f"--domain-id {domain}: give a ROS 2 domain id from 1 to 101")
        ids = [domain]
    else:
        s = random.randrange(len(ids))
        ids = ids[s:] + ids[:s]
    for d in ids:
        f = open(_lock_path(d), "a+")  # noqa: SIM115 (held open for the block)
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            continue
        try:
            yield d
        finally:
            f.close()
        return
    what = f"domain {domain} is" if domain is not None else "every domain id from 1 to 101 is"
    raise InputError(f"--domain-id: {what} held by another coopmanip ros2 run; wait for it or give a free id")


@dataclass
class AgentProcess:
    """One agent's process: its index, namespace, bundle, the process and its log file."""

    agent: int
    ns: str
    bundle: Path
    proc: subprocess.Popen
    log_path: Path

    def ended(self) -> str | None:
        """Why the process cannot answer any more (it ended, with its status), or ``None``."""
        rc = self.proc.poll()
        if rc is None:
            return None
        how = f"signal {signal.Signals(-rc).name}" if rc < 0 else f"status {rc}"
        last = self.last_line()
        return f"its process (pid {self.proc.pid}) ended with {how}" + (f": {last}" if last else "")

    def last_line(self) -> str:
        try:
            lines = [x for x in self.log_path.read_text(errors="replace").splitlines() if x.strip()]
        except OSError:
            return ""
        return lines[-1].removeprefix("coopmanip: ") if lines else ""


def _start_agent(i: int, ns: str, bundle: Path, env: dict, folder: Path) -> AgentProcess:
    log_path = folder / f"agent{i}.log"
    parent = os.getpid()
    cmd = [sys.executable, "-m", "coopmanip.cli", "ros2", "agent", str(bundle), "--ns", ns]
    with open(log_path, "wb") as out:
        proc = subprocess.Popen(
            cmd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # a terminal's Ctrl-C reaches this process only: it ends them
            preexec_fn=lambda: die_with_parent(parent),
        )
    log.info("agent %d: pid %d on %s (%s)", i, proc.pid, ns, bundle)
    return AgentProcess(i, ns, bundle, proc, log_path)


def _stop_agents(agents: list[AgentProcess]) -> None:
    """SIGINT to each agent still running, SIGKILL after GRACE_S; every one waited for."""
    for a in agents:
        if a.proc.poll() is None:
            a.proc.send_signal(signal.SIGINT)
    for a in agents:
        try:
            a.proc.wait(timeout=GRACE_S)
        except subprocess.TimeoutExpired:
            log.warning("agent %d (pid %d) ignored SIGINT; killing it", a.agent, a.proc.pid)
            a.proc.kill()
            a.proc.wait()


@dataclass(frozen=True)
class Ros2Run:
    """A ``ros2 run``'s outcome (``run``'s) and how each agent's process ended: ``(agent, status,
    last line of its output)``; the domain id it ran on."""

    outcome: RunOutcome
    agents: tuple[tuple[int, int, str], ...]
    domain_id: int


@contextlib.contextmanager
def _environment(domain: int, discovery: str) -> Iterator[dict]:
    """This process's environment with the run's domain, for the agents and (for the block) for rclpy here."""
    keys = {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery}
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update(keys)
    try:
        yield dict(os.environ)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _simulator(opts: PlantOptions, domain: int, discovery: str, ended: list):
    def simulate(rs: RunSetup, progress):
        agents: list[AgentProcess] = []
        names = opts.names(rs.plant.n_agents)
        with tempfile.TemporaryDirectory(prefix="coopmanip-ros2-") as tmp, _environment(domain, discovery) as env:
            try:
                for i, ns in enumerate(names):
                    bundle = write_bundle(rs, i, Path(tmp) / f"agent{i}")
                    agents.append(_start_agent(i, ns, bundle, env, Path(tmp)))
                live = replace(opts, liveness=lambda i: agents[i].ended(), domain_id=domain)
                live = replace(live, extra_attrs={"ros2_domain_id": domain, "ros2_processes": len(agents)})
                return simulate_plant(rs, progress, live)
            finally:
                _stop_agents(agents)
                ended.extend((a.agent, a.proc.returncode, a.last_line()) for a in agents)

    return simulate


def ros2_run(
    scenario,
    out: str | Path,
    *,
    options: PlantOptions | None = None,
    domain_id: int | None = None,
    discovery: str = "LOCALHOST",
    **run_kwargs,
) -> Ros2Run:
    """``coopmanip run`` of ``scenario`` into ``out`` with each agent in its own ROS 2 process (module
    docstring); ``run_kwargs`` as :func:`coopmanip.app.run.run` takes them (``text``, ``duration``,
    ``figures``, ``overwrite``, ``progress``, ``folder``, ``view3d``)."""
    from .interface import require

    require()  # one line when the extra is missing, before anything is built
    ended: list = []
    with hold_domain(domain_id) as domain:
        outcome = run(
            scenario, out, simulator=_simulator(options or PlantOptions(), domain, discovery, ended), **run_kwargs
        )
    return Ros2Run(outcome, tuple(ended), domain)
