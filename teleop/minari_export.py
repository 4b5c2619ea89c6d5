"""A demo folder as a Minari dataset: the offline-RL format other people's loaders already read.

Why Minari's own API (`minari.create_dataset_from_buffers` with `EpisodeBuffer`s, then
`storage.update_episode_metadata`) and not its file layout by hand: the layout and its metadata are
Minari's to change, and the library keeps `minari.load_dataset` and `recover_environment()` working.
(`minari.DataCollector` would re-simulate the actions through the env, but it needs jax; the stored states
are the record, so they go in as they are and the export checks that they read back bit for bit.)

What a dataset holds, per episode: observations as the env's Dict space (`observation`,
`achieved_goal`, `desired_goal`, T+1 rows s_0..s_T, the reset observation first), actions (T, as stored:
float64, the values the env was stepped with), rewards, terminations (all false: these tasks never end
early), truncations (true at the last step: the time limit or the recorder's cut ended it), the reset seed
and options (`initial_quat`, `goal_quat`), and the file's `episode` metadata under `goal_sagail`. The
env spec is stored, so `dataset.recover_environment()` makes the env (its module, `shadowhand_env`, must
be importable). Storage: Minari's `arrow` format (pyarrow; `hdf5` would need h5py).

Where: Minari keeps datasets under a root directory (`MINARI_DATASETS_PATH`, else ~/.minari/datasets).
`export_minari` takes the root explicitly (`datasets_dir`; the CLI defaults to `$MINARI_DATASETS_PATH`,
else `./minari_datasets`), so an export never writes to ~/.minari unless asked. The dataset is built in a
hidden partial root beside it and moved in when complete and verified: a failed export leaves nothing
that would block the next one.
"""

from __future__ import annotations

import os
import re
import shutil
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from teleop.mcap_io import FINAL_TOPIC, DemoFileError, load_episodes, read_messages

DATA_FORMAT = "arrow"
DEFAULT_DIR = "minari_datasets"
_ID = re.compile(r"^([A-Za-z0-9_.-]+/)*[A-Za-z0-9_.-]+$")


class ExportError(ValueError):
    """An export that cannot be made; the message says why in one line."""


@dataclass(frozen=True)
class ExportResult:
    dataset_id: str
    path: Path  # the dataset's directory
    datasets_dir: Path  # the root to point MINARI_DATASETS_PATH at
    episodes: int
    steps: int
    skipped: list[tuple[str, str]]  # (file, reason) for demo files that did not load
    seconds: float


def dataset_id_for(name: str) -> str:
    """`name` as a Minari dataset id: `[namespace/]name-vN`, `-v0` added where no version is given."""
    name = name.strip().strip("/")
    if not name or not _ID.match(name):
        raise ExportError(f"dataset name {name!r}: use letters, digits, '-', '_', '.', and '/' for a namespace")
    return name if re.search(r"-v\d+$", name) else f"{name}-v0"


def default_datasets_dir() -> Path:
    return Path(os.environ.get("MINARI_DATASETS_PATH") or DEFAULT_DIR)


@contextmanager
def _datasets_root(root: Path) -> Iterator[None]:
    """Minari reads its root from the environment at each call: point it at `root` for the block only."""
    saved = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = saved


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _final_desired_goal(ep) -> np.ndarray:
    """The goal that goes with s_T: the file's /final message (the Episode carrier keeps T goals)."""
    try:
        final = read_messages(ep.path, FINAL_TOPIC) if ep.path else []
    except DemoFileError:
        final = []
    if final and "desired_goal" in final[0]:
        return np.asarray(final[0]["desired_goal"], dtype=np.float64)
    return np.asarray(ep.desired_goals[-1], dtype=np.float64)


def _buffer(i: int, ep):
    from minari.data_collector import EpisodeBuffer

    T = len(ep)
    dg = np.concatenate([ep.desired_goals, _final_desired_goal(ep)[None]])
    observations = {
        "observation": np.asarray(ep.observations, dtype=np.float64),
        "achieved_goal": np.asarray(ep.achieved_goals, dtype=np.float64),
        "desired_goal": dg,
    }
    truncations = np.zeros(T, dtype=bool)
    truncations[-1] = True
    md = ep.metadata
    options = {k: md[k] for k in ("initial_quat", "goal_quat") if md.get(k) is not None} or None
    seed = md.get("seed")
    return EpisodeBuffer(
        id=i,
        seed=None if seed is None else int(seed),
        options=options,
        observations=observations,
        actions=np.asarray(ep.actions, dtype=np.float64),
        rewards=np.asarray(ep.rewards, dtype=np.float64),
        terminations=np.zeros(T, dtype=bool),
        truncations=truncations,
    )


def _env_spec(env_id: str):
    import gymnasium as gym

    import shadowhand_env  # noqa: F401  (registers the ids)

    if env_id not in gym.registry:
        raise ExportError(f"env {env_id!r} is not registered here; cannot store its spec")
    return gym.spec(env_id)


def _spaces(spec, obs_dim: int, goal_dim: int, action_dim: int):
    """The env's Dict observation space, and its action box in float64: the stored actions are the
    float64 values the env was stepped with, and casting them to the env's float32 would lose bits."""
    from gymnasium import spaces

    box = spaces.Box(-np.inf, np.inf, shape=(goal_dim,), dtype=np.float64)
    obs = spaces.Dict({"observation": spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64),
                       "achieved_goal": box, "desired_goal": box})  # fmt: skip
    return obs, spaces.Box(-1.0, 1.0, shape=(action_dim,), dtype=np.float64)


def verify(dataset, episodes) -> None:
    """Every exported array equals the stored one, bit for bit (raises ExportError naming the first that
    differs)."""
    stored = list(episodes)
    got = 0
    for i, (ep_data, ep) in enumerate(zip(dataset.iterate_episodes(), stored, strict=False)):
        got += 1
        want = {"observation": ep.observations, "achieved_goal": ep.achieved_goals}
        for key, arr in want.items():
            if not np.array_equal(ep_data.observations[key], arr):
                raise ExportError(f"episode {i}: exported {key} differs from the stored one")
        if not np.array_equal(ep_data.observations["desired_goal"][:-1], ep.desired_goals):
            raise ExportError(f"episode {i}: exported desired_goal differs from the stored one")
        if not (np.array_equal(ep_data.actions, ep.actions) and np.array_equal(ep_data.rewards, ep.rewards)):
            raise ExportError(f"episode {i}: exported actions or rewards differ from the stored ones")
    if got != len(stored):
        raise ExportError(f"the dataset holds {got} episodes, expected {len(stored)}")


def export_minari(
    demo_dir: str | os.PathLike,
    name: str,
    *,
    datasets_dir: str | os.PathLike | None = None,
    author: str = "goal-sagail",
    check: bool = True,
) -> ExportResult:
    """Write the demos under `demo_dir` as Minari dataset `name` under `datasets_dir` (see the module
    docstring). Refuses an existing dataset id; demo files that do not load are skipped and listed."""
    import minari

    t0 = time.perf_counter()
    dataset_id = dataset_id_for(name)
    root = Path(datasets_dir) if datasets_dir is not None else default_datasets_dir()
    final = root / dataset_id
    if final.exists():
        raise ExportError(f"{final}: a dataset with id {dataset_id!r} exists already; pick another name or version")
    loaded = load_episodes(demo_dir)
    eps = loaded.require(demo_dir, ExportError)
    env_ids = sorted({str(ep.metadata.get("env_id")) for ep in eps})
    if len(env_ids) != 1:
        raise ExportError(f"{demo_dir}: episodes of several envs ({', '.join(env_ids)}); export one env a dataset")
    spec = _env_spec(env_ids[0])
    obs_space, action_space = _spaces(spec, eps[0].observations.shape[1], eps[0].achieved_goals.shape[1],
                                      eps[0].actions.shape[1])  # fmt: skip
    sources = sorted({str(ep.metadata.get("source", "unknown")) for ep in eps})
    root.mkdir(parents=True, exist_ok=True)
    partial = root / f".{dataset_id.replace('/', '__')}.partial"
    shutil.rmtree(partial, ignore_errors=True)  # a killed earlier export of the same id
    try:
        with _datasets_root(partial), warnings.catch_warnings():
            # Minari's advice on metadata a local export has no value for (a code link, an email).
            warnings.filterwarnings("ignore", message="`(code_permalink|author_email)` is set to None")
            dataset = minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=[_buffer(i, ep) for i, ep in enumerate(eps)],
                env=spec,
                eval_env=spec,
                algorithm_name=f"goal-sagail demos ({', '.join(sources)})",
                author=author,
                code_permalink=None,
                action_space=action_space,
                observation_space=obs_space,
                description=f"{len(eps)} demo episodes of {env_ids[0]} exported from {Path(demo_dir).name} by "
                "`sagail export`; per-episode recording metadata under 'goal_sagail'.",
                data_format=DATA_FORMAT,
                requirements=["goal-sagail"],
            )
            dataset.storage.update_episode_metadata(
                [{"goal_sagail": _jsonable(ep.metadata), "source_path": Path(ep.path or "").name} for ep in eps],
                list(range(len(eps))),
            )
            if check:
                verify(dataset, eps)
        built = partial / dataset_id
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(built, final)
        for ns_file in partial.rglob("namespace_metadata.json"):  # a namespace's own record, if new here
            target = root / ns_file.relative_to(partial)
            if not target.exists():
                os.replace(ns_file, target)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return ExportResult(dataset_id, final, root, len(eps), int(sum(len(e) for e in eps)), list(loaded.errors),
                        time.perf_counter() - t0)  # fmt: skip
