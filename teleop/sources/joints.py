"""`joints`: a joint-stream file (teleop.joint_stream: CSV or JSON lines) as a source of JointFrames.

A recorded session exported this way can be recorded again: `episodes()` returns the file's episode
boundaries and goals (seed, initial_quat, goal_quat as w,x,y,z) so the recorder can replay them exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from teleop import joint_stream, leap
from teleop.frames import JointFrame
from teleop.sources.base import Source, register


@dataclass(frozen=True)
class JointsConfig:
    path: str = field(metadata={"flag": "input"})  # the joint-stream file (.csv or .jsonl)


@register
class JointsFile(Source):
    """Settings: `JointsConfig`. stats: frames, episodes, joints_in_file (24, or 20 actuators expanded), fps."""

    name = "joints"
    produces = "joints"
    Config = JointsConfig

    def __init__(self, config: JointsConfig):
        super().__init__()
        self.path = Path(config.path)
        self.stream: joint_stream.JointStream | None = None
        self._i = 0

    def open(self) -> None:
        if self.stream is None:
            s = joint_stream.read_joint_stream(self.path)
            self.stream = s
            self.stats.update(
                frames=0,
                episodes=len(s.episodes) if s.episodes is not None else 0,
                joints_in_file=s.joints_in_file,
                fps=round(leap.frame_rate(s.timestamp_us), 2),
            )
        super().open()

    def read(self, observation=None) -> JointFrame | None:
        if self.stream is None:
            self.open()
        s = self.stream
        if self._i >= len(s.timestamp_us):
            return None
        i = self._i
        self._i += 1
        self.stats["frames"] += 1
        ep = None if s.episode is None else int(s.episode[i])
        return JointFrame(int(s.timestamp_us[i]), s.positions[i].copy(), ep)

    def episodes(self) -> list[dict] | None:
        if self.stream is None:
            self.open()
        return None if self.stream.episodes is None else [dict(e) for e in self.stream.episodes]
