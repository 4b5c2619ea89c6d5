"""A run folder's files: config.json, metrics.csv, checkpoint.pt and the per-epoch policy snapshots.

The trainer writes them and `evaluate`, `compare` and demo generation read them; their layout is known here
only, so the training loop stays Algorithm 1 and readers need not import it. `train_config` turns the command
line's settings into a run's config, the one way `sagail train` and `sagail sweep` both do it.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path

import numpy as np
import torch

from learner.config import AUTHORS_OPTIONS, TrainConfig, make_config, parse_override
from learner.ddpg import DDPG, DDPGParams
from learner.envs import EnvInfo, env_info, make_env
from learner.selection import Route
from shadowhand_env.files import atomic_path, atomic_write

CHECKPOINT = "checkpoint.pt"
SNAPSHOTS = "policies"  # policies/epoch-0012.pt: the policy after each epoch (to pick an expert by its success)
METRICS = "metrics.csv"
CONFIG = "config.json"
RECORDS = "checksums.json"  # sha256 of config.json and metrics.csv, checked when `compare` reads them
FORMAT = "goal-sagail-checkpoint/1"
ROUTE_COLUMNS = [f"route_{r.name.lower()}" for r in Route]
PHASE_COLUMNS = ("time_collect_s", "time_store_s", "time_disc_s", "time_policy_s", "time_eval_s")
COLUMNS = [
    "epoch", "env_steps", "success_rate", "mean_return", "train_success_rate", "gail_weight",
    "expert_batch_fraction", "expert_buffer_episodes", "agent_buffer_episodes", *ROUTE_COLUMNS,
    "critic_loss", "actor_loss", "q_mean", "bc_loss", "q_filter_pass", "disc_loss", "disc_expert_acc",
    "disc_agent_acc", "wall_time_s", "epoch_time_s", *PHASE_COLUMNS,
]  # fmt: skip
TIME_COLUMNS = ("wall_time_s", "epoch_time_s", *PHASE_COLUMNS)
"""Wall-clock columns: machine-dependent, so left out of determinism checks. The phase columns say where an
epoch's time went: collecting episodes (env steps and policy inference), routing/storing/normalisers,
discriminator updates, policy updates (HER sampling, GAIL reward, DDPG step) and the evaluation."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed from; reported, never silently restarted."""


class RunRecordError(ValueError):
    """config.json or metrics.csv edited or damaged since the trainer wrote it (one line)."""


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_records(run_dir: Path) -> dict:
    try:
        records = json.loads((run_dir / RECORDS).read_text())
    except (OSError, ValueError):
        return {}  # none (a run from before checksums) or unreadable: the files are read unchecked
    return records if isinstance(records, dict) else {}


def write_record(run_dir: Path, name: str, text: str) -> None:
    """Write a run record (config.json, metrics.csv) and its sha256 into checksums.json. The checksums are
    written first and accept the file's previous content too, so a run killed between the two writes still
    checks; each file is atomic on its own."""
    run_dir = Path(run_dir)
    data = text.encode()
    records = _read_records(run_dir)
    previous = (run_dir / name).read_bytes() if (run_dir / name).exists() else None
    accepted = [_sha256(data)] + ([_sha256(previous)] if previous is not None and previous != data else [])
    records[name] = accepted
    atomic_write(run_dir / RECORDS, json.dumps(records, indent=1) + "\n")
    atomic_write(run_dir / name, data)


def _checked_text(run_dir: Path, name: str) -> str:
    """A run record's text, checked against checksums.json where the run has one."""
    path = Path(run_dir) / name
    data = path.read_bytes()
    accepted = _read_records(Path(run_dir)).get(name)
    if isinstance(accepted, list) and accepted and _sha256(data) not in accepted:
        raise RunRecordError(f"{path} does not match its sha256 in {RECORDS} (edited or damaged since training)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise RunRecordError(f"{path} is not UTF-8 text (damaged)") from None


def _to_torch(obj):
    """Checkpoint payload as tensors/containers only, so it loads with torch.load(weights_only=True)."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, dict):
        return {k: _to_torch(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_torch(v) for v in obj)
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


CHECKSUM_KEY = "sha256"  # of the payload's content (`_digest`), stored inside the checkpoint


def _digest(obj, h=None) -> str:
    """sha256 over a payload's keys, tensor dtypes, shapes and bytes, and scalars: torch's zip format does
    not check its own bytes, so a few zeroed bytes in a tensor would otherwise load as other weights."""
    top = h is None
    h = hashlib.sha256() if top else h
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, dict):
        h.update(f"D{len(obj)}".encode())
        for k in sorted(obj, key=repr):
            h.update(repr(k).encode())
            _digest(obj[k], h)
    elif isinstance(obj, (list, tuple)):
        h.update(f"L{len(obj)}".encode())
        for v in obj:
            _digest(v, h)
    else:
        h.update(f"S{obj!r}".encode())
    return h.hexdigest() if top else ""


def save_state(obj: dict, path: Path) -> None:
    payload = _to_torch(obj)
    payload[CHECKSUM_KEY] = _digest(payload)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)  # straight to disk: R_B of the paper preset is ~300 MB


def _load_state(path: Path, what: str, lead: str = "") -> dict:
    """A checkpoint or policy snapshot, checked for our format; any failure is one CheckpointError line."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a damaged file
        why = (str(exc).strip().splitlines() or [""])[0][:200]
        raise CheckpointError(f"{lead}{path} is unreadable ({type(exc).__name__}: {why})") from exc
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{lead}{path} is not a {FORMAT} {what}")
    stored = state.pop(CHECKSUM_KEY, None)  # files from before checksums load unverified
    if stored is not None and stored != _digest(state):
        raise CheckpointError(f"{lead}{path} is damaged (its content does not match its sha256)")
    return state


def read_checkpoint(run_dir: Path) -> dict:
    path = Path(run_dir) / CHECKPOINT
    if not path.exists():
        raise CheckpointError(f"cannot resume: no {CHECKPOINT} in {run_dir}")
    return _load_state(path, "checkpoint", "cannot resume: ")


def read_snapshot(run_dir, epoch: int) -> dict:
    path = Path(run_dir) / SNAPSHOTS / f"epoch-{epoch:04d}.pt"
    if not path.exists():
        have = sorted(p.stem.removeprefix("epoch-") for p in (Path(run_dir) / SNAPSHOTS).glob("epoch-*.pt"))
        raise CheckpointError(f"no policy snapshot for epoch {epoch} in {run_dir} (have: {', '.join(have) or 'none'})")
    return _load_state(path, "policy snapshot")


def metrics_csv(rows: list[dict]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row.get(k, "")) for k in COLUMNS})
    return out.getvalue()


def _fmt(v):
    return repr(float(v)) if isinstance(v, float) else v


def read_metrics(run_dir) -> list[dict]:
    """metrics.csv's rows (checked against checksums.json); a malformed file is one RunRecordError line."""
    path = Path(run_dir) / METRICS
    rows = list(csv.DictReader(io.StringIO(_checked_text(run_dir, METRICS), newline="")))
    missing = [c for c in ("epoch", "env_steps", "success_rate") if rows and c not in rows[0]]
    if missing or any(None in r for r in rows):
        raise RunRecordError(f"{path}: not a metrics table (columns {missing or 'beyond the header'})")
    return rows


def read_config(run_dir) -> TrainConfig:
    path = Path(run_dir) / CONFIG
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.json)")
    text = _checked_text(run_dir, CONFIG)
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise RunRecordError(f"{path}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise RunRecordError(f"{path}: not a run configuration (a JSON {type(data).__name__})")
    return TrainConfig.from_dict(data)


def build_policy(run_dir, epoch: int | None = None, env_id: str | None = None) -> tuple[TrainConfig, EnvInfo, DDPG]:
    """The trained agent of a run folder (for `sagail evaluate` and demo generation): the latest one, or the
    policy saved after `epoch` (1-based, as in metrics.csv). `env_id` runs it on another goal env with the
    same observation, goal and action sizes (EggRotate's policy on BlockRotateXYZ: a sibling-task expert);
    the config stays the run's, the info is that of the env the policy runs on."""
    state = read_checkpoint(Path(run_dir)) if epoch is None else read_snapshot(run_dir, epoch)
    cfg = TrainConfig.from_dict(state["config"])
    trained = _env_info(cfg.env_id)
    info = trained
    if env_id is not None and env_id != cfg.env_id:
        info = _env_info(env_id)
        have, want = _sizes(info), _sizes(trained)
        if have != want:
            raise ValueError(f"{run_dir}: its policy was trained on {cfg.env_id} ({want}); {env_id} has {have}")
    agent = DDPG(info.obs_dim, info.goal_dim, info.act_dim, info.max_u, DDPGParams.from_config(cfg))
    if epoch is None:
        agent.load_state_dict(state["agent"])
    else:
        agent.load_policy_state_dict(state["agent"])
    return cfg, info, agent


def train_config(
    algo: str, env_id: str, out, *, preset: str = "paper", seed: int | None = None, demos: str | None = None,
    epochs: int | None = None, sets=(), authors_options: bool = False, threads: int | None = None,
    quiet: bool = False, resume: bool = False,
) -> tuple[TrainConfig, frozenset[str]]:  # fmt: skip
    """`sagail train`'s settings -> (its TrainConfig, the fields set on purpose, which a resume checks).

    The one resolution `sagail train` and each `sagail sweep` trial use, so a trial is the run its printed
    command line would make. `sets` are FIELD=VALUE texts (`--set`). A resumed run given no epochs (neither
    `epochs` nor `--set epochs=`) keeps its own length from config.json.
    """
    overrides = dict(AUTHORS_OPTIONS) if authors_options else {}
    overrides.update(parse_override(s) for s in sets)
    overrides.update(algo=algo, env_id=env_id, out=str(out), seed=seed, demos=demos)
    if epochs is not None:
        overrides["epochs"] = epochs
    elif resume and "epochs" not in overrides and (Path(out) / "config.json").exists():
        overrides["epochs"] = json.loads((Path(out) / "config.json").read_text()).get("epochs")
    if threads:
        overrides["torch_threads"] = threads
    if quiet:
        overrides["progress"] = False
    cfg = make_config(preset, **overrides)
    return cfg, frozenset(k for k, v in overrides.items() if v is not None)


def last_epoch(run_dir) -> int:
    """The last epoch metrics.csv records (0 when there is none): what a restart continues after."""
    path = Path(run_dir) / METRICS
    if not path.exists():
        return 0
    rows = read_metrics(run_dir)
    return int(rows[-1]["epoch"]) if rows else 0


def _env_info(env_id: str) -> EnvInfo:
    env = make_env(env_id)
    try:
        return env_info(env, env_id)
    finally:
        env.close()


def _sizes(info: EnvInfo) -> str:
    u = f"{info.max_u:g}"
    return f"observation {info.obs_dim}, goal {info.goal_dim}, action {info.act_dim} in [-{u}, {u}]"
