"""`sagail replay PATH [--episode K] [--save FILE.rrd | --video FILE.mp4]`: demos in rerun (thin over
`teleop.replay`), or as a video (`teleop.video`)."""

from __future__ import annotations

import argparse
import sys


def _size(text: str) -> tuple[int, int]:
    try:
        w, _, h = text.lower().partition("x")
        size = (int(w), int(h or w))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, got {text!r}") from None
    if min(size) < 8 or max(size) > 2048:
        raise argparse.ArgumentTypeError(f"camera size {text!r} out of range (8..2048)")
    return size


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", metavar="PATH", help="a demo file (.mcap) or a folder of them")
    p.add_argument("--episode", metavar="K", help="only episode K (index in the folder, or its episode id)")
    p.add_argument("--save", metavar="FILE.rrd", help="write a .rrd file instead of spawning the viewer")
    p.add_argument(
        "--joints",
        metavar="NAMES",
        help="commanded-vs-actual plots for these joints: comma-separated names or 'all' "
        "(default WRJ1,FFJ2,MFJ2,RFJ2,LFJ2,THJ4,THJ1)",
    )
    p.add_argument("--camera", action="store_true", help="also log PyBullet camera frames (JPEG)")
    p.add_argument("--camera-size", type=_size, default=(256, 256), metavar="WxH", help="camera frame size")
    p.add_argument(
        "--resim",
        action="store_true",
        help="re-simulate the recorded actions in a fresh env and report the largest state deviation "
        "(no viewer; add --save to also write the .rrd); exit 1 when it exceeds --tolerance",
    )
    p.add_argument("--tolerance", type=float, default=0.0, help="--resim: largest deviation accepted (default 0)")
    p.add_argument(
        "--video",
        metavar="FILE.mp4",
        help="write the rendered scene with the target, 25 fps, goal distance and hold count overlaid (no rerun)",
    )
    p.add_argument("--video-size", type=_size, default=(320, 320), metavar="WxH", help="--video frame size")


def run_video(args: argparse.Namespace) -> int:
    from teleop.video import write_video

    result = write_video(args.path, args.video, episode=args.episode, size=args.video_size)
    print(
        f"replay: {result.episodes} episode(s), {result.frames} frames -> {result.path} in {result.seconds:.1f} s",
        file=sys.stderr,
    )
    return 0


def run(args: argparse.Namespace) -> int:
    from teleop.replay import parse_joints, replay, resimulate_path

    parse_joints(args.joints)  # fail on a bad name before any work
    if getattr(args, "video", None):
        return run_video(args)
    status = 0
    if args.resim:
        results = resimulate_path(args.path, args.episode)
        for r in results:
            where = f"step {r.worst_step}, observation[{r.worst_component}]"
            how = "reset with options" if r.reset_with_options else "reset with the seed"
            print(
                f"resim {r.name}: max |obs - file| = {r.max_observation_deviation:.3g} ({where}), "
                f"max |achieved_goal - file| = {r.max_achieved_goal_deviation:.3g}; {how}"
            )
        worst = max(r.max_deviation for r in results)
        print(f"resim: {len(results)} episode(s), largest deviation {worst:.3g}")
        if worst > args.tolerance:
            print(
                f"sagail replay: error: re-simulation deviates by {worst:.3g} (> {args.tolerance:g})",
                file=sys.stderr,
            )
            status = 1
        if args.save is None:
            return status
    result = replay(
        args.path,
        episode=args.episode,
        save=args.save,
        joints=args.joints,
        camera=args.camera,
        camera_size=args.camera_size,
    )
    target = str(result.path) if result.path else "the rerun viewer"
    print(f"replay: {len(result.episodes)} episode(s) -> {target} in {result.seconds:.2f} s")
    return status
