"""Copy run folders' records (config.json, metrics.csv) into docs/results/runs/, the shipped form of a run.

    python scripts/ship_records.py RUN_DIR [RUN_DIR ...] --to docs/results/runs/hand-z-grid

Each RUN_DIR becomes TO/<its folder name>/ with its metrics.csv as it is and its config.json with `out` set
to the record's own path below docs/results (what tests/test_run_records.py checks): the record says where
it lives, and the checkpoint-holding run folder stays where it ran. A record already there is replaced only
by a run that has at least as many epochs, so a re-ship never shortens a curve.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from learner.runs import last_epoch, read_config, read_metrics
from shadowhand_env.files import atomic_write

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def ship(run_dir: Path, to: Path) -> tuple[Path, int]:
    """(record folder, epochs shipped); raises ValueError when the record there is longer."""
    rows = read_metrics(run_dir)
    read_config(run_dir).validate()  # a record must load with this code
    dest = to / run_dir.name
    shipped = last_epoch(dest)  # records number their epochs 1..n (tests/test_run_records.py)
    if shipped > len(rows):
        raise ValueError(f"{dest} holds {shipped} epochs, {run_dir} only {len(rows)}")
    config = json.loads((run_dir / "config.json").read_text())
    config["out"] = str(dest.resolve().relative_to(RESULTS))
    dest.mkdir(parents=True, exist_ok=True)
    atomic_write(dest / "config.json", json.dumps(config, indent=2) + "\n")
    atomic_write(dest / "metrics.csv", (run_dir / "metrics.csv").read_bytes())
    return dest, len(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--to", type=Path, required=True, help="a folder under docs/results/runs")
    args = p.parse_args()
    to = args.to.resolve()
    if not to.is_relative_to(RESULTS / "runs"):
        raise SystemExit(f"ship_records: --to {args.to} is not under {RESULTS / 'runs'}")
    for run in args.runs:
        try:
            dest, n = ship(run, to)
        except (OSError, ValueError) as exc:
            raise SystemExit(f"ship_records: {run}: {exc}") from None
        print(f"{run} -> {dest.relative_to(ROOT)} ({n} epochs)")


if __name__ == "__main__":
    main()
