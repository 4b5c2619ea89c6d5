"""Live latency: from a frame's arrival at the recorder to its control step being logged to the viewer.

    python benchmarks/live_latency.py                  # --display rrd: and none, 2 attempts of 100 steps
    python benchmarks/live_latency.py --attempts 1 --recording grab.json.lz

A loopback Leap service replays a real recording from ../shared/data/leap (looped, timestamps continued)
as protocol-6 frames in real time; `sagail record --source leap-live` runs on it at 25 Hz, once with the
live view going into a .rrd file and once with no view. For every control step, the clock runs from the
arrival (the receiving thread's perf_counter) of the frame that made the step due to the end of the step's
logging: retargeting, resampling, the env step, the view. The goal: p99 under one control period (40 ms),
and the view costing under 10 ms a step (p50 with the view minus p50 without). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_live_session import real_lines  # noqa: E402  (the loopback service and the looped recording)
from test_sources import leap_server  # noqa: E402

from teleop.record import RecordConfig, record  # noqa: E402


def run(display: str, attempts: int, length: int, recording: str, out: Path) -> dict:
    seconds = attempts * length * 0.04 + 6.0
    lines = real_lines(seconds, recording)
    with leap_server(lines, speed=1.0) as url:
        cfg = RecordConfig(
            source="leap-live",
            out_dir=out,
            source_kwargs={"url": url, "hand": "right", "save": str(out / "leap-stream.jsonl")},
            episodes=attempts,
            episode_length=length,
            display=display,
            reset_s=0.0,
            progress=False,
        )
        t0 = time.perf_counter()
        result = record(cfg)
    lat = dict(result.live or {})
    lat.update(display=display, wall_s=round(time.perf_counter() - t0, 2), attempted=result.attempted)
    return lat


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--attempts", type=int, default=2)
    p.add_argument("--episode-length", type=int, default=100)
    p.add_argument("--recording", default="pinch-57fps.json.lz", help="a file of ../shared/data/leap/")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows = []
        for display in (f"rrd:{tmp / 'view.rrd'}", "none"):
            name = "rrd" if display.startswith("rrd") else "none"
            print(f"live_latency: --display {name} ...", file=sys.stderr, flush=True)
            rows.append(run(display, args.attempts, args.episode_length, args.recording, tmp / name))
            rows[-1]["display"] = name
    by = {r["display"]: r for r in rows}
    cost = round(by["rrd"]["p50_ms"] - by["none"]["p50_ms"], 3) if all("p50_ms" in r for r in rows) else None
    print(json.dumps({"recording": args.recording, "control_period_ms": 40.0, "runs": rows,
                      "display_cost_p50_ms": cost,
                      "p99_under_period": all(r.get("p99_ms", 1e9) < 40.0 for r in rows)}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
