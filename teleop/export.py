"""Kept demos -> a joint-stream file that re-records them exactly.

Why: a demo set recorded from a hand (retargeted on the fly) or a generator can be replayed into the
recorder again (another hold rule, a fixed env, a new file layout) without the hand or the generator.
Each kept episode becomes one episode of the stream: one frame per control tick, stamped exactly on a
tick (episodes laid end to end on one clock from 0: the format wants non-decreasing times), holding the
24 joint targets the recorder commanded (/joint_targets), with the episode's seed and goals. Recording
from that file resets each episode with its seed (which reproduces the goals) and commands the same
targets, so the /step messages come out byte for byte the same (tests/test_record.py checks it).
"""

from __future__ import annotations

import os
from pathlib import Path

from teleop.frames import JointFrame
from teleop.mcap_io import load_episodes
from teleop.timing import CONTROL_PERIOD_NS


def export_joint_stream(
    demo_dir: str | os.PathLike, out_path: str | os.PathLike, *, period_ns: int = CONTROL_PERIOD_NS
) -> dict:
    """Write the demos under `demo_dir` (a directory, a file or a list) to `out_path` (.csv or .jsonl,
    atomic). Returns a summary: episodes and frames written, and the files that could not be used."""
    from teleop.joint_stream import write_joint_stream

    loaded = load_episodes(demo_dir)
    if loaded.errors and not loaded.episodes:
        path, why = loaded.errors[0]
        raise ValueError(f"no readable demos in {demo_dir} ({path}: {why})")
    if not loaded.episodes:
        raise ValueError(f"no demos in {demo_dir}")
    period_us = int(period_ns) // 1000
    frames: list[JointFrame] = []
    episodes: list[dict] = []
    jsonl = Path(out_path).suffix.lower() in (".jsonl", ".ndjson")
    tick = 0
    for k, ep in enumerate(loaded.episodes):
        if ep.joint_targets is None:
            raise ValueError(f"{ep.path}: no /joint_targets channel, cannot export it as a joint stream")
        md = ep.metadata
        info = {
            "episode": k,
            "seed": md.get("seed"),
            "initial_quat": md.get("initial_quat"),
            "goal_quat": md.get("goal_quat"),
        }
        if jsonl:  # JSON lines keeps extra keys: where each episode came from
            info.update(episode_id=md.get("episode_id"), env_id=md.get("env_id"), source=md.get("source"))
        episodes.append(info)
        frames.extend(JointFrame((tick + t) * period_us, ep.joint_targets[t], episode=k) for t in range(len(ep)))
        tick += len(ep)
    write_joint_stream(out_path, frames, episodes)
    return {
        "episodes": len(episodes),
        "frames": len(frames),
        "out": str(out_path),
        "skipped": [f"{p}: {why}" for p, why in loaded.errors],
    }
