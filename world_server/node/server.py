"""The world server's Zenoh shell: publishes frames, truth and events, executes joint commands, keeps
time (docs/world.md, "The Zenoh shell")."""

from __future__ import annotations

import contextlib
import gc
import json
import logging
import queue
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from protocol import keys
from protocol.conventions import Clock
from protocol.guard import Inbox, RateLimitedLog, Rejections
from world_server.cell.layout import CAMERA_RATE_HZ
from world_server.cell.throws import Throw
from world_server.imaging.noise import FrameNoise
from world_server.lab import Lab
from world_server.node.command_intake import accept_command
from world_server.node.config import Task, WorldConfig
from world_server.node.journal import joints_text, log_timing
from world_server.node.publishing import WorldPublisher
from world_server.node.run_stats import RunStats
from world_server.node.timing import deadline_step
from world_server.robot.command_schedule import Command
from world_server.task.calibration import ROBOT_STATE_HZ, TARGET_TOOL_M, CalibrationSession, mount_error_m
from world_server.task.episode import CONTROLLER_LOST, Episode, ThrowResult

__all__ = ["WorldServer", "run"]

log = logging.getLogger("world_server")


# Lockstep: how often a throw is served again after its controller vanished or fell silent mid-throw.
_RESTARTS = 3
_VOIDED = "voided"  # an attempt at a throw given up on to serve it again (never published)
# Before serving a throw again: until the controller's answers to the voided attempt have stopped
# coming for this long, so that none reaches the new attempt.
_SETTLE_S = 0.5


def _throw_params(throw: Throw) -> dict[str, float]:
    """The throw as its start and end events carry it."""
    return dict(x0=throw.x0, y0=throw.y0, z0=throw.z0, v0=throw.v0, theta=throw.theta, phi=throw.phi)


# Valid commands waiting for the simulation: lockstep needs the few that take effect next, realtime
# the latest; a peer flooding commands pushes out only the oldest.
_ANSWER_CAPACITY = 64


class WorldServer:
    """The world's side of a run on one open session: ``run`` serves the throws; ``close`` (or
    leaving its ``with`` block) undeclares every Zenoh handle it declared, in reverse order.

    Parameters
    ----------
    session : zenoh.Session
        The open session.
    lab : Lab
        The simulated cell, set up for ``config.cell``.
    config : WorldConfig
        The world's id, clock, timeouts, noise and cell.
    stop : threading.Event
        Set to end the run at the next step (a signal).
    """

    def __init__(self, session: zenoh.Session, *, lab: Lab, config: WorldConfig, stop: threading.Event):
        self.session = session
        self.lab = lab
        self.config = config
        self.stop = stop
        self.stats = RunStats()
        self.rejections = Rejections(RateLimitedLog(log))
        self._answers: Inbox[Command] = Inbox(_ANSWER_CAPACITY)
        # (throw id, frame) being published: a command for a later one answers nothing that exists.
        self._current = (-1, -1)
        self._controller_alive = threading.Event()
        # How often the controller's token went: a throw whose controller went and came back between
        # two looks at it has lost the controller's state of it all the same.
        self._controller_losses = 0
        self._observer_present = threading.Event()
        self._last_command_wall = 0.0
        # Lockstep: whether a missing answer voids the throw's attempt (to serve it again), and whether one did.
        self._voidable = self._voided = False
        self._losses_at_start = 0  # the controller's losses when the running throw started
        w = config.world_id
        with contextlib.ExitStack() as handles:
            self._publisher = handles.enter_context(
                WorldPublisher(session, lab=lab, config=config, stats=self.stats, rejections=self.rejections)
            )
            handles.enter_context(session.declare_subscriber(keys.robot_command(w), self._on_command))
            liveliness = session.liveliness()
            handles.enter_context(
                liveliness.declare_subscriber(
                    keys.liveliness(w, keys.ROLE_CONTROLLER), self._on_controller_token, history=True
                )
            )
            if config.await_observer:
                handles.enter_context(
                    liveliness.declare_subscriber(
                        keys.liveliness(w, keys.ROLE_OBSERVER), self._on_observer_token, history=True
                    )
                )
            else:
                self._observer_present.set()  # nobody to wait for
            handles.enter_context(liveliness.declare_token(keys.liveliness(w, keys.ROLE_WORLD)))
            self._publisher.put_camera_infos()
            self._handles = handles.pop_all()  # kept declared until close

    def __enter__(self) -> WorldServer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- Zenoh callbacks (Zenoh's threads) -------------------------------------------------------

    def _on_controller_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            if not self._controller_alive.is_set():
                log.info("controller present")
            self._controller_alive.set()
        else:
            log.warning("controller lost: holding the robot still")
            self._controller_losses += 1
            self._controller_alive.clear()

    def _on_observer_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._observer_present.set()

    def _on_command(self, sample: zenoh.Sample) -> None:
        cmd = accept_command(sample.payload.to_bytes(), self._current, self.rejections)
        if cmd is None:
            return
        key, published = (cmd.throw_id, cmd.frame), self.stats.published
        if key in published and key not in self.stats.answered:
            self.stats.answered[key] = latency_s = time.monotonic() - published[key]
            self.stats.frame_to_command_s.append(latency_s)
        self._answers.put(Command(cmd.throw_id, cmd.frame, np.deg2rad(cmd.q_deg), cmd.t_arrive_s, cmd.t_close_s))

    # -- the run ---------------------------------------------------------------------------------

    def wait_for_controller(self) -> bool:
        """A throw needs a controller listening from its first frame (and lockstep, to be
        deterministic, needs it from the first throw on)."""
        if self._controller_alive.is_set():
            return True
        log.info("waiting for a controller (%s)", keys.liveliness(self.config.world_id, keys.ROLE_CONTROLLER))
        deadline = time.monotonic() + self.config.controller_timeout_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            if self._controller_alive.wait(0.1):
                return True
        return False

    def wait_for_observer(self) -> bool:
        """With ``await_observer``: an observer's token has been seen (once is enough)."""
        if self._observer_present.is_set():
            return True
        log.info("waiting for an observer (%s)", keys.liveliness(self.config.world_id, keys.ROLE_OBSERVER))
        deadline = time.monotonic() + self.config.controller_timeout_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            if self._observer_present.wait(0.1):
                return True
        if not self.stop.is_set():
            log.error("no observer within %.0f s", self.config.controller_timeout_s)
        return False

    def run(self, throws: list[Throw]) -> list[ThrowResult] | None:
        """Serve the throws; None when a controller (or the awaited observer) did not appear in time."""
        started = time.perf_counter()
        self._publisher.warm_up()  # while the peers start
        log.info("warmed up in %.0f ms", 1e3 * (time.perf_counter() - started))
        if not self.wait_for_observer():
            return None if not self.stop.is_set() else []
        results = []
        for throw_id, throw in enumerate(throws, start=self.config.first_throw_id):
            if self.stop.is_set():
                break
            if not self.wait_for_controller():
                return None if not self.stop.is_set() else results
            if self.stats.first_start is None:
                if self.config.clock is Clock.REALTIME:
                    self._publisher.warm_up_links()  # the peers are linked now
                self.stats.first_start = time.perf_counter()
            result = self._serve_throw(throw_id, throw)
            self.stats.last_end = time.perf_counter()
            if result is None:
                break
            results.append(result)
        return results

    def _serve_throw(self, throw_id: int, throw: Throw) -> ThrowResult | None:
        """Run the throw and publish its end. Lockstep: a throw whose controller vanished mid-throw
        (its link's lease ran out on a stalled machine) or left a frame unanswered for the command
        timeout (a loaded machine) is served again from its release once the controller is back,
        up to ``_RESTARTS`` times, so the run stays the run it would have been; a voided attempt gets
        no end event. The last attempt, and realtime, end as before: ``controller_lost``, or the
        robot holding its last command."""
        lockstep = self.config.clock is Clock.LOCKSTEP
        for attempt in range(_RESTARTS + 1):
            served = self._run_throw(throw_id, throw, may_restart=lockstep and attempt < _RESTARTS)
            if served is None:
                return None
            outcome, episode = served
            if outcome.reason != _VOIDED and not (
                lockstep and outcome.reason == CONTROLLER_LOST and attempt < _RESTARTS
            ):
                break
            if not self.wait_for_controller():
                outcome = episode.end(CONTROLLER_LOST)
                break
            self._settle()  # the attempt's late answers dropped here: none reaches the next attempt
            if outcome.reason == CONTROLLER_LOST:
                log.warning("throw %d: the controller is back, serving the throw again from its release", throw_id)
            self.stats.throws_restarted += 1
        with self.stats.stages.timed("publish"):
            self._publisher.publish_end(throw_id, outcome, episode, **_throw_params(throw))
        return outcome

    def _run_throw(self, throw_id: int, throw: Throw, *, may_restart: bool) -> tuple[ThrowResult, Episode] | None:
        """One attempt at the throw, from its start event to its outcome (its end not published);
        ``may_restart``: a missing answer voids it (reason ``_VOIDED``). None when the run is stopping."""
        self._voidable, self._voided = may_restart, False
        self._losses_at_start = self._controller_losses
        lab, cfg = self.lab, self.config
        episode = Episode(lab, cfg.cell, throw_id, throw, cfg.seed, cfg.max_flight_s)
        self._drain_answers()
        stages = self.stats.stages
        self.stats.published, self.stats.answered = {}, {}  # new objects: the callback may hold the old
        with stages.timed("publish"):
            self._publisher.publish_start(throw_id, **_throw_params(throw))
        log.info("throw %d started: %s", throw_id, throw.as_degrees_dict())

        realtime = cfg.clock is Clock.REALTIME
        wall_start = time.monotonic()
        noise = FrameNoise(cfg.noise, throw_id)
        frame, outcome = 0, None
        self._last_command_wall = time.monotonic()
        holding = False
        while outcome is None:
            if self.stop.is_set():
                return None
            if self._controller_lost() or self._voided:
                episode.hold()
                outcome = episode.end(_VOIDED if self._voided else CONTROLLER_LOST)
                break
            stages.ticks += 1
            if realtime:
                lag_s = time.monotonic() - (wall_start + frame / CAMERA_RATE_HZ)
                self.stats.ticks.begin(throw_id, frame, frame if episode.streaming else -1, lag_s)
            if episode.streaming:
                stages.frames += 1
                episode.frames += 1
                self._current = (throw_id, frame)
                if realtime:
                    self.stats.realtime.frame_started(lag_s)
                complete = self._publisher.publish_tick(throw_id, frame, episode, noise)
                # With a camera frame lost the controller answers only once the next frame shows
                # the pair will stay incomplete: waiting would time out, and taking whatever answer
                # happens to be queued would make the run depend on timing. The robot keeps its
                # last command; the late answer is passed over.
                if cfg.clock is Clock.LOCKSTEP and complete:
                    episode.schedule.expect(frame)
            if realtime:
                self._take_latest(episode, frame)
                # No frames go out during the grip test after the first contact: no commands are due.
                silent = episode.streaming and time.monotonic() - self._last_command_wall > cfg.command_watchdog_s
                if silent and not holding:
                    log.warning(
                        "throw %d frame %d: no command for %.2f s, holding the robot still at %s deg",
                        throw_id,
                        frame,
                        cfg.command_watchdog_s,
                        joints_text(episode.q_rad),
                    )
                    episode.hold()  # commands stopped: stand still, do not coast
                holding = silent
            outcome = self._step_frame(episode, frame)
            frame += 1
            if realtime:
                self.stats.ticks.end()
                with stages.timed("wait"):
                    self.stop.wait(max(0.0, wall_start + frame / CAMERA_RATE_HZ - time.monotonic()))

        self.stats.commands_late += episode.schedule.late
        return outcome, episode

    # -- the calibration task ------------------------------------------------------------------

    def run_session(self) -> str | None:
        """Serve the calibration task's session until its controller leaves (``"calibration_done"``),
        the session limit (``"session_limit"``) or a stop (``"stopped"``); None when no controller
        (or awaited observer) came in time."""
        if not self.wait_for_observer():
            return None if not self.stop.is_set() else "stopped"
        if not self.wait_for_controller():
            return None if not self.stop.is_set() else "stopped"
        cfg, stages = self.config, self.stats.stages
        session = CalibrationSession(
            self.lab,
            cfg.cell,
            p_tool_ball=TARGET_TOOL_M + mount_error_m(cfg.cameras.cell_seed),
            state_every=round(cfg.cell.rate_hz / ROBOT_STATE_HZ),
        )
        self._drain_answers()
        self.stats.published, self.stats.answered = {}, {}
        self.stats.first_start = time.perf_counter()
        with stages.timed("publish"):
            self._publisher.publish_session_start(session)
        log.info("calibration session started (limit %.0f s of simulated time)", cfg.session_limit_s)
        frames = int(cfg.session_limit_s * CAMERA_RATE_HZ)
        wall_start, frame, reason = time.monotonic(), 0, None
        while reason is None:
            if self.stop.is_set():
                reason = "stopped"
            elif not self._controller_alive.is_set():
                reason = "calibration_done"
            elif frame >= frames:
                reason = "session_limit"
            if reason is not None:
                break
            self._losses_at_start = self._controller_losses  # a session has no throw to serve again
            stages.ticks += 1
            stages.frames += 1
            session.frames += 1
            self._current = (session.throw_id, frame)
            if cfg.clock is Clock.REALTIME:
                lag_s = time.monotonic() - (wall_start + frame / CAMERA_RATE_HZ)
                self.stats.ticks.begin(session.throw_id, frame, frame, lag_s)
                self.stats.realtime.frame_started(lag_s)
            self._publisher.publish_session_tick(frame, session)
            if cfg.clock is Clock.LOCKSTEP:
                session.schedule.expect(frame)
            else:
                self._take_latest(session, frame)
            for _ in range(cfg.cell.steps_per_frame):
                if cfg.clock is Clock.LOCKSTEP:
                    with stages.timed("wait"):
                        self._await_due(session)
                with stages.timed("physics"):
                    session.step()
            frame += 1
            if cfg.clock is Clock.REALTIME:
                self.stats.ticks.end()
                with stages.timed("wait"):
                    self.stop.wait(max(0.0, wall_start + frame / CAMERA_RATE_HZ - time.monotonic()))
        self.stats.last_end = time.perf_counter()
        self.stats.commands_late += session.schedule.late
        with stages.timed("publish"):
            self._publisher.publish_session_end(session, reason)
        return reason

    def _step_frame(self, episode: Episode, tick: int) -> ThrowResult | None:
        """Simulate one frame tick's physics steps (fewer if the throw ends), each after the
        answers it needs (lockstep) or the commands that came (realtime); the throw's result once
        it has ended. Timed by hand: a timed block per step cost more than the wait it measured."""
        clock, lockstep = time.perf_counter, self.config.clock is Clock.LOCKSTEP
        wait_s = physics_s = 0.0
        outcome = None
        for i in range(self.config.cell.steps_per_frame):
            started = clock()
            if lockstep:
                self._await_due(episode)
            elif i:
                # As a robot controller takes a command at its next cycle: one that comes while
                # this tick's steps are simulated still meets an effect step among them.
                self._take_latest(episode, tick)
            stepping = clock()
            outcome = episode.step()
            physics_s += clock() - stepping
            if lockstep:
                wait_s += stepping - started
            if outcome is not None:
                break
        self.stats.stages.add("wait", wait_s)
        self.stats.stages.add("physics", physics_s)
        return outcome

    def _await_due(self, episode: Episode) -> None:
        """Lockstep: before simulating the next step, have every answer that takes effect there."""
        while not self._voided and (frame := episode.schedule.missing_before(episode.step_index)) is not None:
            if not self._await_answer(episode, frame) and not self._voided:
                self.stats.answers_missed += 1
                episode.schedule.give_up(frame)

    def _await_answer(self, episode: Episode, frame: int) -> bool:
        """Wait for the answer to ``frame``, scheduling other awaited answers that come first;
        False when it did not come (timeout, counted; or the run is stopping)."""
        deadline = time.monotonic() + self.config.command_timeout_s
        while not self.stop.is_set() and not self._controller_lost():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._voided = self._voidable
                if not self._voided:
                    self.stats.command_timeouts += 1
                log.warning(
                    "no command for throw %d frame %d within %.1f s: %s",
                    episode.throw_id,
                    frame,
                    self.config.command_timeout_s,
                    "serving the throw again from its release" if self._voided else "holding the last one",
                )
                return False
            try:
                answer = self._answers.get(timeout=min(remaining, 0.1))
            except queue.Empty:
                continue
            if answer.throw_id != episode.throw_id or not episode.schedule.is_expected(answer.frame):
                continue  # a stale answer, or one to a frame not delivered whole: passed over
            self._last_command_wall = time.monotonic()
            episode.submit(answer)
            if answer.frame == frame:
                return True
        return False

    def _controller_lost(self) -> bool:
        """Whether this throw's controller went (and perhaps came back) since the throw started."""
        return not self._controller_alive.is_set() or self._controller_losses != self._losses_at_start

    def _take_latest(self, episode: Episode, tick: int) -> None:
        """Realtime: take the commands that came, before simulating the episode's next step."""
        schedule, step = episode.schedule, episode.step_index
        for answer in self._drain_answers():
            if answer.throw_id == episode.throw_id:
                self._last_command_wall = time.monotonic()
                spf = schedule.steps_per_frame
                deadline = deadline_step(answer.frame, schedule.effect_step(answer.frame), spf)
                self.stats.realtime.command_taken(step, deadline, spf)
                latency_s = self.stats.answered.get((answer.throw_id, answer.frame))
                self.stats.ticks.command_taken(answer.throw_id, answer.frame, tick, step, deadline, latency_s)
                episode.submit(answer)

    def _drain_answers(self) -> list[Command]:
        return self._answers.drain()

    def _settle(self) -> None:
        """Wait until no answer has come for ``_SETTLE_S`` (at most the command timeout), dropping them."""
        deadline = time.monotonic() + self.config.command_timeout_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            try:
                self._answers.get(timeout=_SETTLE_S)
            except queue.Empty:
                return

    def run_stats(self, throws: int, wall_s: float) -> dict:
        """The run's timing as plain JSON values: per-stage seconds, every frame-to-command
        latency (s), the realtime ledger (None in lockstep) and the render cache's use."""
        realtime = self.config.clock is Clock.REALTIME
        stats = self.stats.as_dict(throws, wall_s, realtime, self._publisher.render_cache_stats())
        if (camera_ms := self._publisher.camera_stage_ms()) is not None:
            stats["camera_stage_ms_per_frame"] = camera_ms
            stats["camera_stage_cpu_ms_per_frame"] = self._publisher.camera_stage_ms(cpu=True)
        return stats

    def close(self) -> None:
        """Undeclare every handle (the token first, the publishers last) and log what was dropped."""
        self._handles.close()
        self.rejections.flush()
        if dropped := sum(self._answers.dropped().values()):
            log.warning("%d valid commands dropped unused: more came than the world could take", dropped)


def run(
    zenoh_config: zenoh.Config,
    config: WorldConfig,
    *,
    throws: list[Throw],
    stop: threading.Event,
    stats_path: Path | None = None,
) -> int:
    """Serve ``throws``; return the process exit code. With ``stats_path``, the run's timing
    (``run_stats``) is written there as JSON at the end."""
    lab = Lab(config.cell, cell_seed=config.cameras.cell_seed, disturbances=config.disturbances)
    with zenoh.open(zenoh_config) as session, lab:
        if config.task is Task.CALIBRATION:
            return _serve_calibration(session, lab, config, stop, stats_path)
        with WorldServer(session, lab=lab, config=config, stop=stop) as server:
            # The set-up's objects live as long as the process: collections need not walk them again
            # (a full collection over them can hold a realtime frame back by tens of ms).
            gc.freeze()
            started = time.perf_counter()
            try:
                results = server.run(throws)
            finally:
                gc.unfreeze()  # so that what the set-up made is freed at exit
        stats = server.run_stats(len(results or ()), time.perf_counter() - started)
        log_timing(stats)
        if stats_path is not None:
            Path(stats_path).write_text(json.dumps(stats) + "\n")
        if results is None:
            log.error("no controller (or awaited observer) within %.0f s", config.controller_timeout_s)
            return 2
        caught = sum(r.caught for r in results)
        render_ms = 1e3 * np.median(server.stats.render_s) if server.stats.render_s else float("nan")
        log.info(
            "done: %d/%d throws caught; commands rejected %s, timed out %d%s; frames dropped %d; "
            "render median %.2f ms/frame",
            caught,
            len(results),
            server.rejections.counts() or 0,
            server.stats.command_timeouts,
            f", late {server.stats.commands_late}" if server.stats.commands_late else "",
            server.stats.frames_dropped,
            render_ms,
        )
    return 0


def _serve_calibration(
    session: zenoh.Session, lab: Lab, config: WorldConfig, stop: threading.Event, stats_path: Path | None
) -> int:
    with WorldServer(session, lab=lab, config=config, stop=stop) as server:
        started = time.perf_counter()
        reason = server.run_session()
    stats = server.run_stats(0, time.perf_counter() - started)
    log_timing(stats)
    if stats_path is not None:
        Path(stats_path).write_text(json.dumps(stats) + "\n")
    if reason is None:
        log.error("no controller (or awaited observer) within %.0f s", config.controller_timeout_s)
        return 2
    log.info(
        "calibration done (%s): commands rejected %s, timed out %d; render median %.2f ms/frame",
        reason,
        server.rejections.counts() or 0,
        server.stats.command_timeouts,
        1e3 * np.median(server.stats.render_s) if server.stats.render_s else float("nan"),
    )
    return 0
