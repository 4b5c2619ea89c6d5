"""Shared by the Leap sources: pick one hand side and hold its last pose through frames that lack it."""

from __future__ import annotations

from teleop.frames import HandFrame
from teleop.sources.base import SourceError

SIDES = ("right", "left")


def check_side(hand: str) -> str:
    if hand not in SIDES:
        raise SourceError(f"hand must be 'right' or 'left', not {hand!r}")
    return hand


class HandHold:
    """Puts the chosen hand first in every frame; where a frame lacks it (out of view, or dropped for NaN
    positions) the last seen pose is held with the new timestamp and the frame counted, never a crash.
    Frames before the hand was ever seen pass through without it (the retargeter then holds neutral).
    `tracked` on the frame returned says whether the hand was really in it."""

    def __init__(self, side: str):
        self.side = check_side(side)
        self.last = None
        self.missing = 0

    def __call__(self, frame: HandFrame) -> HandFrame:
        h = frame.hand(self.side)
        seen = h is not None
        others = tuple(x for x in frame.hands if x.side != self.side)
        if h is None:
            self.missing += 1
            if self.last is None:
                return HandFrame(frame.timestamp_us, frame.hands, frame.frame_id, frame.raw, tracked=False)
            h = self.last
        else:
            self.last = h
        return HandFrame(frame.timestamp_us, (h,) + others, frame.frame_id, frame.raw, tracked=seen)
