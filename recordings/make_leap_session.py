"""Make `recordings/leap/teleop-session.json.lz`: a Leap-format session of the synthetic teleoperator.

The synthetic teleoperator (hand mode) drives `sagail record` for a few episodes while every Leap frame it
emits is kept, as `leap-live` keeps what the Leap service sent; the frames are then written as a
leapjs-playback recording (format 1, lz-string). Replaying that file with the same seed,
`sagail record --source leap-replay --input recordings/leap/teleop-session.json.lz --seed 8 --episodes 4`,
records the same episodes again: the session is reproducible from its raw hand stream.
Usage: python recordings/make_leap_session.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from teleop.leap import write_playback
from teleop.record import RecordConfig, record
from teleop.sources.base import Source, make_source, register

OUT = Path(__file__).parent / "leap" / "teleop-session.json.lz"
SEED, EPISODES = 8, 4
FRAMES: list = []


@register
class _Tee(Source):
    """The teleoperator, with every frame it emits kept aside."""

    name = "teleoperator-tee"
    produces = "hand"
    closed_loop = True

    def __init__(self, **kwargs) -> None:
        super().__init__()
        self.inner = make_source("synthetic", **kwargs)

    def open(self) -> None:
        self.inner.open()

    def read(self, observation=None):
        frame = self.inner.read(observation)
        if frame is not None:
            FRAMES.append(frame)
        return frame

    def close(self) -> None:
        self.inner.close()


def main() -> None:
    kwargs = {"generator": "teleoperator", "seed": SEED, "duration_s": EPISODES * 4.0}
    with tempfile.TemporaryDirectory() as tmp:
        res = record(RecordConfig(source="teleoperator-tee", out_dir=tmp, source_kwargs=kwargs, episodes=EPISODES,
                                  seed=SEED, progress=False))  # fmt: skip
    meta = {"title": "synthetic teleoperator session", "seed": SEED, "episodes": EPISODES, "kept": res.kept}
    write_playback(OUT, FRAMES, format_version=1, metadata=meta)
    print(f"{OUT}: {len(FRAMES)} frames, {EPISODES} episodes ({res.kept} kept when recorded)")


if __name__ == "__main__":
    main()
