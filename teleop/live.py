"""The operator's side of a recording session: the live view, the controls and the terminal, tick by tick.

`teleop.record` runs an attempt through `LiveLoop.attempt` when the session is steered (a live source, a
view, controls or a reset period); otherwise through its plain loop, so an unsteered session's files are
what they always were. An attempt here has three phases, every tick of each shown in the view and on the
terminal:

    reset (--reset-s: the new goal and a countdown) -> wait (a live source: until the tracked hand is
    seen) -> run (one env step a tick, up to the episode length)

Each tick the controls are polled once: `next`, `redo` and `quit` end the attempt at once (the recorder
judges, retries or closes); `pause` freezes the phase (ticks are still read, so the stream stays in real
time, but the env does not step) until `resume`. The latency of a step, from the arrival of the frame that
made it due to the end of its logging, is kept for `benchmarks/live_latency.py`.
"""

from __future__ import annotations

import shutil
import sys
import time
from dataclasses import dataclass

import numpy as np

from shadowhand_env.joints import joints_to_action
from teleop.rollout import Rollout, RolloutBuilder, StreamEnded
from teleop.timing import CONTROL_PERIOD_S
from teleop.view import LiveState, LiveView


class Terminal:
    """One status line rewritten in place on a TTY; elsewhere (a log, a pipe) only the event lines."""

    def __init__(self, stream=None, tty: bool | None = None, min_interval_s: float = 0.1) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(self.stream.isatty()) if tty is None else tty
        self.min_interval_s, self._last, self._shown = min_interval_s, 0.0, False

    def status(self, text: str) -> None:
        if not self.tty:
            return
        now = time.monotonic()
        if now - self._last < self.min_interval_s:
            return
        self._last = now
        width = shutil.get_terminal_size((100, 20)).columns - 1
        self.stream.write("\r" + text[:width] + "\033[K")
        self.stream.flush()
        self._shown = True

    def event(self, text: str) -> None:
        if self.tty and self._shown:
            self.stream.write("\r\033[K")
            self._shown = False
            self._last = 0.0
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


@dataclass(frozen=True)
class AttemptInfo:
    """What the session knows of the attempt about to run (for the view and the status line)."""

    attempt: int
    total: int | None
    kept: int
    attempted: int
    goal_quat: np.ndarray
    goal_angle: float | None


class LiveLoop:
    """Runs steered attempts; owns the view, the controls and the terminal, and closes them."""

    def __init__(self, source, env, *, hold_steps: int, reset_s: float, wait_for_hand: bool,
                 view: LiveView | None = None, controls=None, terminal: Terminal | None = None) -> None:  # fmt: skip
        self.source, self.env, self.hold_steps = source, env, int(hold_steps)
        self.reset_ticks = int(round(max(0.0, float(reset_s)) / CONTROL_PERIOD_S))
        self.wait_for_hand = bool(wait_for_hand)
        self.view, self.controls = view, controls
        self.terminal = terminal if terminal is not None else Terminal()
        self.spec = getattr(env.unwrapped, "goal_spec", None)
        self.tick = 0  # ticks shown this run (the view's `step` timeline)
        self.paused = False
        self.verdict: str | None = None  # the last attempt's outcome, shown through the next reset
        self.tracked_steps = 0  # steps of the last attempt whose frame had the tracked hand
        self.latencies_ms: list[float] = []
        self._hand_seen: bool | None = None

    def say(self, text: str) -> None:
        self.terminal.event(text)

    def _distance(self, obs) -> float | None:
        if self.spec is None:
            return None
        return float(self.spec.distance(obs["achieved_goal"], obs["desired_goal"]))

    def _command(self) -> str | None:
        if self.controls is None:
            return None
        for err in getattr(self.controls, "errors", ())[:]:
            self.say(f"record: controls: {err} (skipped)")
            self.controls.errors.remove(err)
        cmd = self.controls.poll()
        if cmd == "pause" and not self.paused:
            self.paused = True
            self.say("record: paused (space or `resume` to go on)")
        elif cmd == "resume" and self.paused:
            self.paused = False
            self.say("record: resumed")
        return cmd

    def _track(self, seen: bool) -> None:
        if not self.wait_for_hand or seen == self._hand_seen:
            self._hand_seen = seen if self.wait_for_hand else None
            return
        if self._hand_seen is not None:
            self.say("record: hand seen again" if seen else "record: hand lost (holding its last pose)")
        self._hand_seen = seen

    def attempt(self, feed, obs, length: int, info: AttemptInfo) -> tuple[Rollout | StreamEnded, str]:
        """Run one attempt -> (its rollout, or StreamEnded, and the operator action: none/next/redo/quit)."""
        built = RolloutBuilder(obs)
        countdown = self.reset_ticks
        phase = "reset" if countdown else ("wait" if self.wait_for_hand else "run")
        hold, distance, done = 0, self._distance(obs), False
        self.tracked_steps = 0
        while True:
            due = feed.next(obs)
            if due is None:
                return StreamEnded(built.steps), "none"
            frame, q = due
            cmd = self._command()
            if cmd in ("next", "redo", "quit"):
                self.verdict = None
                return built.rollout(obs), cmd
            seen = bool(getattr(frame, "tracked", True))
            self._track(seen)
            stepped = False
            if self.paused:
                status = "paused"
            elif phase == "reset":
                countdown -= 1
                head = f"{self.verdict}; " if self.verdict else ""
                status = f"{head}resetting: attempt {info.attempt + 1} starts in {countdown * CONTROL_PERIOD_S:.1f} s"
                if countdown <= 0:
                    phase = "wait" if self.wait_for_hand else "run"
            elif phase == "wait" and not seen:
                status = "waiting for a hand"
            else:
                phase = "run"
                obs, done, _ = built.step(self.env, obs, frame, q, joints_to_action(q))
                self.tracked_steps += seen
                hold = hold + 1 if built.rows["successes"][-1] else 0
                distance = self._distance(obs)
                status = f"holding {hold} of {self.hold_steps + 1}" if hold else "recording"
                stepped = True
            self._show(status, obs, frame if seen else None, info, hold, distance)
            if stepped:
                arrival = getattr(self.source, "last_arrival_s", None)
                if arrival is not None:
                    self.latencies_ms.append((time.perf_counter() - arrival) * 1e3)
                if built.steps >= length or done:
                    self.verdict = None
                    return built.rollout(obs), "none"

    def _show(self, status, obs, frame, info: AttemptInfo, hold, distance) -> None:
        stats = getattr(self.source, "stats", {})
        fps = float(stats.get("fps", 0.0) or 0.0)
        dropped = sum(int(stats.get(k, 0) or 0) for k in ("bad_messages", "malformed_frames", "oversized_messages"))
        if self.view is not None:
            self.view.log(LiveState(
                step=self.tick, status=status, attempt=info.attempt, kept=info.kept, attempted=info.attempted,
                hold=hold, hold_steps=self.hold_steps, goal_angle=info.goal_angle, distance=distance, fps=fps,
                dropped=dropped, observation=obs["observation"], goal_quat=info.goal_quat, frame=frame,
            ))  # fmt: skip
        self.tick += 1
        total = f"/{info.total}" if info.total is not None else ""
        angle = f"{info.goal_angle:.2f}" if info.goal_angle is not None else "?"
        dist = f"{distance:.2f}" if distance is not None else "?"
        self.terminal.status(
            f"attempt {info.attempt + 1}{total} | goal {angle} rad | distance {dist} | hold {hold}/>{self.hold_steps}"
            f" | kept {info.kept}/{info.attempted} | {fps:.0f} fps | dropped {dropped} | {status}"
        )

    def latency(self) -> dict:
        """p50/p99/max of frame arrival -> step logged, ms (empty when the source gives no arrival times)."""
        if not self.latencies_ms:
            return {}
        a = np.asarray(self.latencies_ms)
        return {"steps": int(a.size), "p50_ms": round(float(np.percentile(a, 50)), 3),
                "p99_ms": round(float(np.percentile(a, 99)), 3), "max_ms": round(float(a.max()), 3)}  # fmt: skip

    def close(self, keep_view: bool = True) -> None:
        try:
            if self.controls is not None:
                self.controls.close()
        finally:
            self.terminal.close()
            if self.view is not None:
                self.view.close(keep_view)
