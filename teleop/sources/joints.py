"""`joints`: a joint-stream file (teleop.joint_stream: CSV or JSON lines) as a source of JointFrames.

A recorded session exported this way can be recorded again: `episodes()` returns the file's episode
boundaries and goals (seed, initial_quat, goal_quat as w,x,y,z) so the recorder can replay them exactly.
`open()` validates the whole file in one pass that keeps only the episode table; `read()` then parses the
file again frame by frame, so memory does not grow with the file (a 200 MB stream recorded for two episodes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from teleop import joint_stream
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
        self.index: joint_stream.StreamIndex | None = None
        self._frames = None

    def open(self) -> None:
        if self.index is None:
            s = self.index = joint_stream.scan_joint_stream(self.path)
            self.stats.update(
                frames=0,
                episodes=len(s.episodes) if s.episodes is not None else 0,
                joints_in_file=s.joints_in_file,
                fps=round(s.fps, 2),
            )
            self._frames = joint_stream.iter_joint_frames(self.path)
        super().open()

    def read(self, observation=None) -> JointFrame | None:
        if self.index is None:
            self.open()
        frame = next(self._frames, None)
        if frame is not None:
            self.stats["frames"] += 1
        return frame

    def close(self) -> None:
        if self._frames is not None:
            self._frames.close()  # the file the lazy reader holds open
        super().close()

    def episodes(self) -> list[dict] | None:
        if self.index is None:
            self.open()
        return None if self.index.episodes is None else [dict(e) for e in self.index.episodes]
