"""``coopmanip ros2 sim SCENARIO``: the exact plant as a ROS 2 node, its agents elsewhere, in lockstep.

The plant is the compiled loop of ``coopmanip run`` (:func:`coopmanip.sim.compiled.build_loop`)
built with ``external = True``: the same plant, disturbances, failures, sensor model, logging
and events, with each control instant handed out instead of computed. At control tick ``c``
(step ``k = c control_every``, ``t = k dt``) the node publishes ``/clock`` and every working
agent's reading on ``NS/joint_states`` (its sensors applied by the loop: noise, encoder
rounding, delay, as the robot's own sensors would), waits for every working agent's command
on ``NS/effort_controller/commands`` with its outputs on ``NS/coopmanip/outputs`` (or its stop
on ``/diagnostics``), hands them to the loop in agent order and lets it hold them over
``[t, t + control_period)``. A failed agent gets no reading and owes no command.

Nothing hangs: the first tick waits at most ``startup_timeout`` (discovery included), every
other one ``timeout``; a missing command is an ``agent_timeout`` event naming the agent and
the tick, an agent whose process ended (``liveness``) an ``agent_lost`` event, a message that
is not the agent's protocol an ``agent_fault`` event; the run then stops there (status
``stopped``) and is written as any stopped run. Ctrl-C / SIGTERM: ``interrupted``.

:func:`plant_simulator` gives the ``simulator`` of :func:`coopmanip.app.run.run`, so results.h5
and metrics.json are written by ``run``'s own pipeline, with ``transport = "ros2"``.
"""

from __future__ import annotations

import logging
import math
import time as _time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..app.build import RunSetup
from ..errors import InputError
from ..io.results import SimulationResult
from . import interface as itf

__all__ = ["PlantOptions", "plant_simulator", "simulate_plant"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlantOptions:
    """``namespaces`` (one per agent; default ``/agent<i>``), ``timeout`` (s a tick waits for its
    commands), ``startup_timeout`` (s the first tick waits, discovery included), ``liveness(i)``
    (why agent i cannot answer any more, e.g. its process ended, or ``None``), ``domain_id``
    (``None``: ``ROS_DOMAIN_ID`` of the environment)."""

    namespaces: Sequence[str] | None = None
    timeout: float = 10.0
    startup_timeout: float = 60.0
    liveness: Callable[[int], str | None] | None = None
    domain_id: int | None = None
    extra_attrs: dict = field(default_factory=dict)

    def names(self, n: int) -> list[str]:
        ns = list(self.namespaces) if self.namespaces else [itf.namespace(None, i) for i in range(n)]
        if len(ns) != n:
            raise InputError(f"--ns: {len(ns)} namespaces for {n} agents; give one per arm, in order")
        if len(set(ns)) != n:
            raise InputError(f"--ns: {ns} repeats a namespace; every agent needs its own")
        return ns


def _refusal(rs: RunSetup) -> str | None:
    """Why the plant node cannot run ``rs``: what an agent bundle cannot hold (continuous-time
    control, a law without a compiled twin), or a run on the Python implementation."""
    from ..app.bundles import bundle_refusal

    why = bundle_refusal(rs)
    if why:
        return why
    cfg = rs.config
    if cfg.implementation != "compiled":
        return (
            f"the ROS 2 plant is the compiled loop, and this run would use the Python implementation "
            f"({cfg.implementation_reason})"
        )
    return None


# --- the exchange with the agents ---------------------------------------------------------


@dataclass
class _Reply:
    commands: deque = field(default_factory=deque)  # torques (N m), in arrival order
    outputs: dict = field(default_factory=dict)  # tick -> (layout, values)
    stops: dict = field(default_factory=dict)  # tick -> AgentStop
    asked: int = 0  # readings sent


class _Exchange:
    """The plant node's publishers and subscriptions, and what the agents sent."""

    def __init__(self, rclpy, context, namespaces: list[str], joints: list[tuple[str, ...]]):
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.ns, self.joints = namespaces, joints
        self.JointState, self.Clock = JointState, Clock
        self.node = rclpy.create_node("coopmanip_plant", context=context)
        q = itf.qos()
        self.clock = self.node.create_publisher(Clock, itf.CLOCK, q)
        self.states = [self.node.create_publisher(JointState, itf.joint_states_topic(n), q) for n in namespaces]
        self.replies = [_Reply() for _ in namespaces]
        self.subs = []
        for i, n in enumerate(namespaces):
            self.subs.append(
                (
                    self.node.create_subscription(Float64MultiArray, itf.command_topic(n), self._on_command(i), q),
                    self.node.create_subscription(Float64MultiArray, itf.outputs_topic(n), self._on_outputs(i), q),
                )
            )
        self.node.create_subscription(DiagnosticArray, itf.DIAGNOSTICS, self._on_diagnostics, q)
        self.faults: dict[int, str] = {}

    def _on_command(self, i: int):
        def cb(msg) -> None:
            self.replies[i].commands.append(np.array(msg.data, dtype=float))

        return cb

    def _on_outputs(self, i: int):
        def cb(msg) -> None:
            try:
                tick, layout, values = itf.read_outputs(msg)
            except ValueError as e:
                self.faults.setdefault(i, str(e))
                return
            self.replies[i].outputs[tick] = (layout, values)

        return cb

    def _on_diagnostics(self, msg) -> None:
        for st in msg.status:
            stop = itf.read_stop(st)
            if stop is not None and st.hardware_id in self.ns:
                self.replies[self.ns.index(st.hardware_id)].stops[stop.tick] = stop

    def connected(self, i: int) -> bool:
        """Agent i's node is matched: it subscribes to its joint states and publishes both topics."""
        cmd, out = self.subs[i]
        return (
            self.states[i].get_subscription_count() > 0
            and cmd.get_publisher_count() > 0
            and out.get_publisher_count() > 0
        )

    def send(self, tick: int, t: float, readings) -> None:
        """/clock and each working agent's reading of control tick ``tick`` (time ``t``, s)."""
        from builtin_interfaces.msg import Time

        sec = math.floor(t)
        stamp = Time(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))
        self.clock.publish(self.Clock(clock=stamp))
        for i, r in enumerate(readings):
            if r is None:
                continue
            msg = self.JointState()
            msg.header.stamp = stamp
            msg.name = list(self.joints[i])
            msg.position = itf.float_array(r[0])
            msg.velocity = itf.float_array(r[1])
            self.states[i].publish(msg)
            self.replies[i].asked += 1

    def reply(self, i: int, tick: int):
        """Agent i's answer for ``tick``: an AgentStop, ``(tau, layout, outputs)``, or ``None`` (not yet)."""
        r = self.replies[i]
        if tick in r.stops:
            return r.stops.pop(tick)
        if tick in r.outputs and r.commands:
            layout, values = r.outputs.pop(tick)
            return r.commands.popleft(), layout, values
        return None


# --- the lockstep loop -----------------------------------------------------------------------


def _wait_connected(ex: _Exchange, executor, deadline: float) -> None:
    """Spin until every agent is matched or the deadline passes (the first tick then times out)."""
    while not all(ex.connected(i) for i in range(len(ex.ns))) and _time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def _answer(loop, ex: _Exchange, i: int, tick: int, ans) -> bool:
    """Hand agent i's answer to the loop; False when the run stopped there."""
    ns = ex.ns[i]
    if isinstance(ans, itf.AgentStop):
        loop.stop_by_agent(i, ans.kind, ans.message, ans.time, ans.value, ans.quantity)
        return False
    tau, layout, values = ans
    want = [tuple(x) for x in loop.output_layouts[i]]
    if [tuple(x) for x in layout] != want or tau.size != len(ex.joints[i]):
        loop.abort_run(
            "agent_fault",
            f"agent {i} ({ns}) at control tick {tick}: its command has {tau.size} torques and outputs {layout}; "
            f"this scenario's agent has {len(ex.joints[i])} joints and outputs {want} (a bundle of another scenario?)",
            i,
        )
        return False
    loop.set_command(i, tau, values)
    return not loop.ended


def _collect(loop, ex: _Exchange, executor, tick: int, t: float, deadline: float, opts: PlantOptions) -> bool:
    """Wait for every working agent's answer of ``tick`` and hand them over in agent order;
    False when the run stopped (an agent's stop, a timeout, a lost agent, a fault)."""
    working = [i for i, r in enumerate(loop.readings()) if r is not None]
    answers: dict[int, object] = {}
    while True:
        for i in working:
            if i not in answers:
                a = ex.reply(i, tick)
                if a is not None:
                    answers[i] = a
        if len(answers) == len(working):
            break
        missing = [i for i in working if i not in answers]
        for i in missing:
            why = ex.faults.get(i) or (opts.liveness(i) if opts.liveness is not None else None)
            if why:
                kind = "agent_fault" if i in ex.faults else "agent_lost"
                loop.abort_run(kind, f"agent {i} ({ex.ns[i]}): {why} at control tick {tick} (t = {t:.4f} s)", i)
                return False
        if _time.monotonic() >= deadline:
            i = missing[0]
            wait = opts.startup_timeout if tick == 0 else opts.timeout
            loop.abort_run(
                "agent_timeout",
                f"agent {i} ({ex.ns[i]}) sent no command for control tick {tick} (t = {t:.4f} s) within {wait:g} s",
                i,
            )
            return False
        executor.spin_once(timeout_sec=0.02)
    return all(_answer(loop, ex, i, tick, answers[i]) for i in working)


def _lockstep(loop, noise, ex: _Exchange, executor, cfg, opts: PlantOptions, progress) -> dict:
    """Run the external loop to its end, one control period at a time; returns its timing attrs:
    ``ros2_startup_s`` (until tick 0 was answered: discovery, the agents' first step),
    ``ros2_ticks`` (ticks answered after it) and ``ros2_lockstep_s`` (their wall time)."""
    E, n_steps = cfg.control_every, cfg.n_steps
    start = _time.monotonic()
    first, ticks = None, 0
    _wait_connected(ex, executor, start + opts.startup_timeout)
    while not loop.ended:
        k = loop.k
        n, tick, t = max(1, min(E, n_steps - k)), k // E, k * cfg.dt
        noise.provide(loop, k, n)
        loop.run(n)  # pauses at the control instant k (before stepping)
        if loop.awaiting:
            ex.send(tick, t, loop.readings())
            deadline = (start + opts.startup_timeout) if tick == 0 else _time.monotonic() + opts.timeout
            if not _collect(loop, ex, executor, tick, t, deadline, opts):
                break
            if first is None:
                first = _time.monotonic()
            else:
                ticks += 1
            loop.run(n)
        if progress is not None and tick % 100 == 0:
            progress(loop.k / max(n_steps, 1))
    end = _time.monotonic()
    return {
        "ros2_startup_s": (first or end) - start,
        "ros2_ticks": ticks,
        "ros2_lockstep_s": end - (first or end),
    }


def simulate_plant(rs: RunSetup, progress: Callable[[float], None] | None, opts: PlantOptions) -> SimulationResult:
    """The run of ``rs`` with its agents as ROS 2 nodes (module docstring): the result of
    :func:`~coopmanip.sim.compiled.simulate_compiled` for the same agents, ``transport = "ros2"``."""
    why = _refusal(rs)
    if why:
        raise InputError(why)
    rclpy = itf.require()
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from ..sim.compiled.loop import build_loop, loop_result
    from ..sim.events import qualify

    cfg, plant = rs.config, rs.plant
    names = opts.names(plant.n_agents)
    loop, noise, limits = build_loop(
        plant, rs.controllers, rs.q0, rs.v0, cfg, rs.disturbances, rs.distribution, external=True
    )
    context = Context()
    rclpy.init(context=context, domain_id=opts.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    status, ex, timing = None, None, {}
    wall0 = _time.perf_counter()
    try:
        ex = _Exchange(rclpy, context, names, [tuple(a.model.names[1:]) for a in rs.arms])
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(ex.node)
        try:
            timing = _lockstep(loop, noise, ex, executor, cfg, opts, progress)
        except KeyboardInterrupt:
            status = "interrupted"
            log.warning("ROS 2 run interrupted at step %d of %d", loop.k, cfg.n_steps)
    finally:
        if ex is not None:
            ex.node.destroy_node()
        context.try_shutdown()
    wall = _time.perf_counter() - wall0
    if progress is not None and status is None:
        progress(1.0)
    res = loop_result(plant, loop, cfg, rs.trajectory, rs.text, wall, limits, rs.controllers, status)
    res.attrs |= {"transport": "ros2", "ros2_namespaces": ",".join(names), "ros2_timeout_s": float(opts.timeout)}
    res.attrs |= timing | opts.extra_attrs
    return qualify(res, plant, cfg)


def plant_simulator(opts: PlantOptions):
    """The ``simulator`` of :func:`coopmanip.app.run.run` that runs the plant node with ``opts``."""
    return lambda rs, progress: simulate_plant(rs, progress, opts)
