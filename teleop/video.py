"""Demos as an MP4: the rendered scene (PyBullet's TinyRenderer, the goal as a translucent cube beside the
palm) at the control rate, 25 fps, with the goal distance and the hold count written on each frame.

Why its own module: a video needs no viewer and no rerun, only the states the file stores (joint
positions and the block pose are set directly, nothing is re-simulated), so it works on a headless
machine and for anyone without rerun. OpenCV writes it (`mp4v`); frames are s_0..s_T of each episode,
episodes one after another.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shadowhand_env import joints as J
from shadowhand_env.goals import rotation_distance
from teleop.hold import DEFAULT_HOLD_STEPS
from teleop.mcap_io import load_episodes

FPS = 25  # the control rate: one frame per state


@dataclass(frozen=True)
class VideoResult:
    path: Path
    episodes: int
    frames: int
    seconds: float


def hold_counts(successes: np.ndarray) -> np.ndarray:
    """Consecutive successes at each state s_0..s_T (s_0 has none: results follow an action)."""
    s = np.asarray(successes, dtype=bool)
    out = np.zeros(s.size + 1, dtype=int)
    for t, ok in enumerate(s):
        out[t + 1] = out[t] + 1 if ok else 0
    return out


def _overlay(img: np.ndarray, lines: list[str], colour) -> None:
    import cv2

    scale = max(0.3, img.shape[0] / 800)
    step = int(round(24 * scale / 0.6))
    width = max(cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] for t in lines)
    cv2.rectangle(img, (0, 0), (width + 14, step * len(lines) + 8), (30, 30, 30), thickness=-1)  # a plain backing
    for i, text in enumerate(lines):
        cv2.putText(img, text, (7, step * (i + 1)), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def write_video(
    path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    episode: str | int | None = None,
    size: tuple[int, int] = (320, 320),
    hold_steps: int = DEFAULT_HOLD_STEPS,
) -> VideoResult:
    """Render the demos under `path` (a file or a folder; `episode` picks one) into `out` (.mp4). Written
    as `out` with `.partial` before the suffix (OpenCV picks the container by the suffix) and renamed."""
    import cv2

    from shadowhand_env.physics import HandPhysics
    from teleop.replay import _pick

    t0 = time.perf_counter()
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    eps = load_episodes(p).require(p)
    if episode is not None:
        eps = [_pick(eps, episode, p)]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f"{out.stem}.partial{out.suffix or '.mp4'}")
    w, h = size
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h))
    if not writer.isOpened():
        raise ValueError(f"{out}: OpenCV cannot write an mp4v video there")
    ph = HandPhysics(show_target=True)
    frames = 0
    try:
        for ep in eps:
            obs = np.asarray(ep.observations, dtype=np.float64)
            dg = np.concatenate([ep.desired_goals, ep.desired_goals[-1:]])
            dist = rotation_distance(ep.achieved_goals, dg)
            holds = hold_counts(ep.successes)
            name = str(ep.metadata.get("episode_id") or Path(ep.path or "episode").stem)
            for t, s in enumerate(obs):
                ph.set_joint_positions(s[: J.N_JOINTS])
                ph.set_block_pose(s[-7:-4], s[-4:])
                ph.set_target_pose(dg[t, :3], dg[t, 3:7])
                img = np.ascontiguousarray(ph.render(w, h)[..., ::-1])  # RGB -> OpenCV's BGR
                held = holds[t] > hold_steps
                colour = (80, 220, 80) if held else (255, 255, 255)
                _overlay(img, [f"{name}  t={t}", f"goal distance {dist[t]:.3f} rad", f"hold {holds[t]}"], colour)
                writer.write(img)
                frames += 1
    except BaseException:
        writer.release()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        ph.close()
    writer.release()
    os.replace(tmp, out)
    return VideoResult(out, len(eps), frames, time.perf_counter() - t0)
