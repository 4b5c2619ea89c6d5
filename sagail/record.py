"""`sagail record`: record demos from a hand source into MCAP files (thin over `teleop.record.record`)."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from sagail.errors import UserError

DEFAULT_ENV = "ShadowHandBlockRotateZ-v0"  # = teleop.record.DEFAULT_ENV (not imported: --help stays light)
DEFAULT_EPISODE_STEPS = 100  # the hand tasks' episode length


def add_arguments(p: argparse.ArgumentParser) -> None:
    from shadowhand_env import ENV_IDS
    from teleop.record import load_sources
    from teleop.sources.synthetic import available_generators

    p.add_argument(
        "--source",
        metavar="NAME",
        help=f"hand source: {', '.join(load_sources())}",  # the registry, as the recorder loads it
    )
    src = p.add_argument_group("source input (one, as the source needs)")
    src.add_argument("--input", metavar="FILE", help="file of a file source (leap-replay, joints)")
    src.add_argument(
        "--generator",
        metavar="NAME",
        help=f"synthetic generator (needed by synthetic): {', '.join(available_generators())}",
    )
    src.add_argument("--url", metavar="WS_URL", help="live service (default ws://127.0.0.1:6437/v6.json)")
    p.add_argument("--out", metavar="DIR", help="output dir: episode_*.mcap, session.json")
    p.add_argument("--repair", metavar="DIR", help="rebuild DIR's missing or damaged session.json from its files")
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        metavar="N",
        help="attempted episodes in total (default: all the stream holds; for endless sources 10)",
    )
    p.add_argument("--seed", type=int, default=0, help="run seed: every episode's reset seed derives from it")
    p.add_argument(
        "--env", default=DEFAULT_ENV, metavar="ID", help=f"env id: {', '.join(ENV_IDS)} (default {DEFAULT_ENV})"
    )
    p.add_argument(
        "--hold-steps",
        type=int,
        default=5,
        metavar="K",
        help="keep an episode when the goal is held for more than K consecutive steps (default 5)",
    )
    p.add_argument("--hand", choices=("right", "left"), default="right", help="which tracked hand drives")
    p.add_argument("--episode-length", type=int, default=None, metavar="T", help="control steps an episode")
    p.add_argument("--resume", action="store_true", help="continue the session in --out")
    p.add_argument("--keep", type=int, default=None, metavar="N", help="stop once N episodes are kept")
    live = p.add_argument_group("the operator's side (live sources; any source with --controls)")
    live.add_argument(
        "--display",
        metavar="MODE",
        default=None,
        help="live view: spawn (a local rerun viewer), serve (rerun's web viewer; prints the URL), rrd:PATH "
        "(the same into a .rrd file), none (default: spawn for leap-live with a screen, else serve; none for "
        "file and synthetic sources)",
    )
    live.add_argument(
        "--controls",
        metavar="PATH",
        help="operator commands one word a line from a file or FIFO: next, redo, pause, resume, quit "
        "(the terminal's keys do the same: n/-> next, r/<- redo, space pause/resume, q/Esc quit)",
    )
    live.add_argument(
        "--reset-s",
        type=float,
        default=None,
        metavar="S",
        help="countdown between attempts, showing the new goal (default 2 for live sources, else 0)",
    )
    live.add_argument(
        "--stall-s",
        type=float,
        default=None,
        metavar="S",
        help="end the session (exit 2) when a live stream's timestamps do not advance for S s (default 5)",
    )
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a generator option (repeatable; VALUE is JSON, e.g. --option lag_s=[0.1,0.2] --option mode=joints)",
    )


def parse_options(pairs: list[str]) -> dict:
    import json

    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UserError(f"--option wants KEY=VALUE, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value  # a bare word: a string
    return out


FLAGS = ("input", "generator", "url")  # the source-input flags; a Config field's metadata["flag"] names one


def source_kwargs(name: str, args: argparse.Namespace, episodes: int | None) -> dict:
    """The settings of source `name` from the flags, built on its Config dataclass: --input/--generator/
    --url set the fields whose metadata names them; --hand, the run seed, the live stream's save file,
    --option and a generator's duration (as long as the episodes need) fill the fields the Config has."""
    from teleop.record import load_sources
    from teleop.sources.base import SourceError, source_class
    from teleop.sources.synthetic import SyntheticConfig, generator_class

    load_sources()
    try:
        config = source_class(name).Config
    except SourceError as exc:
        raise UserError(str(exc)) from None
    fields = {f.name: f for f in dataclasses.fields(config)} if config is not None else {}
    by_flag = {f.metadata["flag"]: f for f in fields.values() if "flag" in f.metadata}
    if "generator" in by_flag and args.generator is None:  # a default generator would hide a forgotten flag
        from teleop.sources.synthetic import available_generators

        raise UserError(f"source {name!r} needs --generator NAME; available: {', '.join(available_generators())}")
    kwargs: dict = {}
    for flag in FLAGS:
        value, f = getattr(args, flag), by_flag.get(flag)
        if value is not None:
            if f is None:
                raise UserError(f"source {name!r} takes no --{flag}")
            kwargs[f.name] = value
        elif f is not None and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise UserError(f"source {name!r} needs --{flag}")
    if "hand" in fields:
        kwargs["hand"] = args.hand
    if "seed" in fields:
        kwargs["seed"] = args.seed  # the run seed also seeds a generator
    if "save" in fields:  # a live source keeps the raw stream it received, to record the session again
        from pathlib import Path

        out = Path(args.out)
        k = 1 + sum(1 for _ in out.glob("leap-stream*.jsonl")) if out.is_dir() else 1
        kwargs["save"] = str(out / ("leap-stream.jsonl" if k == 1 else f"leap-stream-{k}.jsonl"))
    options = parse_options(getattr(args, "option", []) or [])
    if "options" in fields:
        if generator_class(kwargs.get("generator", SyntheticConfig.generator)).plans_on_env:
            options.setdefault("env_id", args.env)  # a planning generator rehearses on the same task
        kwargs["options"] = options
    elif options:
        raise UserError(f"source {name!r} takes no --option")
    if "stall_s" in fields and getattr(args, "stall_s", None) is not None:
        kwargs["stall_s"] = args.stall_s
    elif getattr(args, "stall_s", None) is not None:
        raise UserError(f"source {name!r} is not live: --stall-s does not apply")
    if "duration_s" in fields and episodes is not None and not source_class(name).realtime:
        from teleop.timing import CONTROL_PERIOD_S

        kwargs["duration_s"] = episodes * (args.episode_length or DEFAULT_EPISODE_STEPS) * CONTROL_PERIOD_S
    return kwargs


def run(args: argparse.Namespace) -> int:
    from teleop.record import RecordConfig, record
    from teleop.timing import CONTROL_RATE_HZ

    if args.repair is not None:
        return _repair(args.repair)
    missing = [f"--{k}" for k in ("source", "out") if getattr(args, k) is None]
    if missing:
        raise UserError(f"the following arguments are required: {', '.join(missing)} (or --repair DIR)")
    episodes = args.episodes
    if episodes is None and args.input is None:
        episodes = 10  # generators and live sources are not a finite file
    kwargs = source_kwargs(args.source, args, episodes)
    from teleop.sources.base import source_class
    from teleop.view import Display, default_display

    realtime = source_class(args.source).realtime
    display = args.display if args.display is not None else default_display(realtime)
    Display.parse(display)  # a bad MODE fails before anything is opened
    if args.reset_s is not None and args.reset_s < 0:
        raise UserError(f"--reset-s must be >= 0, got {args.reset_s}")
    steered = realtime or display != "none" or args.controls is not None
    cfg = RecordConfig(
        source=args.source,
        out_dir=args.out,
        source_kwargs=kwargs,
        env_id=args.env,
        episodes=episodes,
        seed=args.seed,
        hold_steps=args.hold_steps,
        hand=args.hand,
        resume=args.resume,
        episode_length=args.episode_length,
        keep=args.keep,
        display=display,
        controls=args.controls,
        keyboard=steered and sys.stdin is not None and sys.stdin.isatty(),
        reset_s=args.reset_s,
    )
    result = record(cfg)
    rate = result.steps_per_second
    reasons = ", ".join(f"{k}: {v}" for k, v in sorted(result.rejection_reasons.items())) or "none"
    print(
        f"record: {result.attempted} attempted, {result.kept} kept, {result.rejected} rejected ({reasons}); "
        f"{rate:.0f} steps/s ({rate / CONTROL_RATE_HZ:.1f}x real time) -> {result.out_dir}",
        file=sys.stderr,
    )
    return 0


def _repair(folder: str) -> int:
    from pathlib import Path

    from shadowhand_env.files import FolderLock
    from teleop.session import repair_session

    if not Path(folder).is_dir():
        raise UserError(f"--repair {folder}: not a directory")
    with FolderLock(folder):
        session = repair_session(folder)
    print(f"record: rebuilt {folder}/session.json: {session.attempted} attempts, {session.kept} kept "
          f"(resume with the same flags and --resume)", file=sys.stderr)  # fmt: skip
    return 0
