"""Training configuration: every setting of a run, its presets, and the authors'-code options.

Defaults follow the paper's text; the choices of the authors' public code are one-flag options
(`AUTHORS_OPTIONS`, or any field via `sagail train --set FIELD=VALUE`). Presets only resize the run:

| field                | paper     | cpu (2 cores)  | smoke (tests) |
|----------------------|-----------|----------------|---------------|
| n_cycles (per epoch) | 50        | 10             | 2             |
| episodes_per_cycle   | 40        | 4              | 2             |
| num_envs             | 8         | 4              | 2             |
| n_batches (policy)   | 40        | 40             | 2             |
| batch_size           | 5120      | 256            | 16            |
| disc_batches         | 40        | 10             | 2             |
| disc_batch_size      | 512       | 256            | 16            |
| n_test_episodes      | 100       | 10             | 2             |
| hidden x layers      | 256 x 4   | 256 x 3        | 16 x 2        |
| buffer_size (steps)  | 1e6       | 1e6            | 1e4           |
| epochs               | 50        | 50             | 2             |

cpu keeps the paper's 40 policy batches a cycle but at batch 256 (one 5120 update costs ~130 ms on
2 cores, benchmarks/learner_throughput.py) and collects 4 episodes a cycle instead of 40, so the ratio of sampled
transitions to new env steps stays within ~2x of the paper's (25.6 vs 51 per step); it uses the
authors' 3 x 256 nets and evaluates on 10 episodes. An epoch of cpu is 40 episodes, of paper 2000.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from enum import Enum


class Algo(str, Enum):
    """The four methods. Code asks a member what it turns on instead of comparing names:

    | algo        | imitation (demos in R_E or R_B) | gail (discriminator, GAIL reward) | self_adaptive (R_E grows) |
    |-------------|---------------------------------|-----------------------------------|---------------------------|
    | ddpg-her    | no                              | no                                | no                        |
    | ddpgfd-her  | yes (BC loss, or preloaded)     | no                                | no                        |
    | goal-gail   | yes                             | yes                               | no                        |
    | goal-sagail | yes                             | yes                               | yes                       |

    `TrainConfig.algo` stays the plain name (config.json, checkpoints and recorded sources store it).
    """

    DDPG_HER = "ddpg-her"
    DDPGFD_HER = "ddpgfd-her"
    GOAL_GAIL = "goal-gail"
    GOAL_SAGAIL = "goal-sagail"

    @property
    def imitation(self) -> bool:
        return self is not Algo.DDPG_HER

    @property
    def gail(self) -> bool:
        return self in (Algo.GOAL_GAIL, Algo.GOAL_SAGAIL)

    @property
    def self_adaptive(self) -> bool:
        return self is Algo.GOAL_SAGAIL


ALGOS = tuple(a.value for a in Algo)
PRECISIONS = ("fp32", "bf16")  # of the networks' hidden layers (learner.networks.MLP)


def check_choice(name: str, value, allowed) -> None:
    """One line naming the setting, the bad value and what is allowed (None passes where `allowed` has it)."""
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not one of {', '.join(a for a in allowed if a is not None)}")


# Every numeric setting's range: (int or float, low, high, None allowed). A bracket is inclusive, a
# parenthesis exclusive: "[1, inf)" is at least 1, "[0, 1)" excludes 1 (gamma=1 makes the Q clip 1/(1-gamma)
# infinite). Sizes of 0 would run and learn nothing (n_batches=0) or fail deep inside (hidden=0).
RANGES: dict[str, tuple[type, str, str, bool]] = {
    "seed": (int, "[0", "inf)", False),
    "epochs": (int, "[1", "inf)", False),
    "n_cycles": (int, "[1", "inf)", False),
    "episodes_per_cycle": (int, "[1", "inf)", False),
    "num_envs": (int, "[1", "inf)", False),
    "n_batches": (int, "[1", "inf)", False),
    "batch_size": (int, "[1", "inf)", False),
    "disc_batches": (int, "[1", "inf)", False),
    "disc_batch_size": (int, "[2", "inf)", False),  # half expert, half agent
    "n_test_episodes": (int, "[1", "inf)", False),
    "buffer_size": (int, "[1", "inf)", False),
    "hidden": (int, "[1", "inf)", False),
    "layers": (int, "[1", "inf)", False),
    "gamma": (float, "[0", "1)", False),
    "polyak": (float, "[0", "1]", False),
    "lr_actor": (float, "(0", "inf)", False),
    "lr_critic": (float, "(0", "inf)", False),
    "lr_disc": (float, "(0", "inf)", False),
    "action_l2": (float, "[0", "inf)", False),
    "noise_eps": (float, "[0", "inf)", False),
    "random_eps": (float, "[0", "1]", False),
    "replay_k": (int, "[0", "inf)", False),
    "clip_obs": (float, "(0", "inf)", False),
    "norm_clip": (float, "(0", "inf)", False),
    "prm_loss_weight": (float, "[0", "inf)", False),
    "aux_loss_weight": (float, "[0", "inf)", False),
    "delta_start": (float, "[0", "1]", False),
    "delta_end": (float, "[0", "1]", False),
    "expert_fraction_start": (float, "[0", "1]", False),
    "expert_fraction_end": (float, "[0", "1]", False),
    "anneal_epochs": (int, "[1", "inf)", True),
    "c_comb": (float, "(0", "inf)", True),
    "expert_cap_factor": (int, "[1", "inf)", False),
    "expert_cap": (int, "[1", "inf)", True),
    "trivial_return": (float, "(-inf", "inf)", True),
    "torch_threads": (int, "[1", "inf)", True),
}  # fmt: skip


def check_range(name: str, value, kind: type, lo: str, hi: str, optional: bool) -> None:
    """One line naming the setting, its value and its range; a bool or a string is not a number."""
    if value is None and optional:
        return
    numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not numeric or (kind is int and not isinstance(value, int)):
        raise ValueError(f"{name}={value!r} must be {'an integer' if kind is int else 'a number'} in {lo}, {hi}")
    low, high = float(lo[1:]), float(hi[:-1])
    inside = (value >= low if lo[0] == "[" else value > low) and (value <= high if hi[-1] == "]" else value < high)
    if not inside or value != value:  # NaN compares false everywhere
        raise ValueError(f"{name}={value!r} is outside {lo}, {hi}")


# The types of the settings that neither RANGES nor the choices in `validate` cover.
_TYPES: dict[str, tuple[type, ...]] = {
    "env_id": (str,), "out": (str,), "demos": (str, type(None)), "preset": (str,),
    "require_final_success": (bool,), "progress": (bool,), "extra": (dict,),
}  # fmt: skip


@dataclass(frozen=True)
class TrainConfig:
    """Immutable: values resolved when a run starts go into a copy (`dataclasses.replace`), so a config
    handed to a run is the one it was given, and the run's state lives on the trainer."""

    algo: str = "ddpg-her"  # ddpg-her | ddpgfd-her | goal-gail | goal-sagail
    env_id: str = "PointReach-v0"  # gymnasium goal-env id
    out: str = "runs/run"  # run folder: config.json, metrics.csv, checkpoint.pt
    demos: str | None = None  # MCAP demo folder (or a note when demos were passed in memory)
    preset: str = "paper"  # the preset the run sizes came from (paper | cpu | smoke)
    seed: int = 0  # the one seeding point of the run
    epochs: int = 50  # epochs to train
    # Algorithm 1's loop sizes
    n_cycles: int = 50  # cycles an epoch
    episodes_per_cycle: int = 40  # episodes collected a cycle
    num_envs: int = 8  # envs stepped side by side while collecting
    n_batches: int = 40  # policy updates a cycle
    batch_size: int = 5120  # transitions a policy update
    disc_batches: int = 40  # discriminator updates a cycle
    disc_batch_size: int = 512  # half expert, half agent transitions
    n_test_episodes: int = 100  # evaluation episodes an epoch
    buffer_size: int = 1_000_000  # R_B capacity in transitions
    # networks and DDPG (HER code values)
    hidden: int = 256  # units a hidden layer (policy, critic, discriminator)
    layers: int = 4  # paper 4 x 256; authors' code 3 x 256
    precision: str = "fp32"  # "bf16": hidden layers under bf16 autocast, faster on AMX CPUs (networks.MLP)
    gamma: float = 0.98  # discount
    polyak: float = 0.95  # target-network averaging: target <- polyak target + (1 - polyak) online
    lr_actor: float = 1e-3  # actor learning rate
    lr_critic: float = 1e-3  # critic learning rate
    lr_disc: float = 1e-3  # discriminator learning rate
    action_l2: float = 1.0  # L2 penalty on the actor's (normalised) actions
    noise_eps: float = 0.2  # Gaussian exploration noise, std in action units
    random_eps: float = 0.3  # probability of a uniformly random exploration action
    replay_k: int = 4  # HER 'future' ratio: k relabelled per original (80% at k = 4)
    clip_obs: float = 200.0  # observations clipped to +-this before normalising
    norm_clip: float = 5.0  # normalised inputs clipped to +-this many std
    target_update: str = "cycle"  # soft update once per cycle (HER code) or after every "batch"
    q_clip: str = "auto"  # "auto": [-1/(1-g), delta_max/(1-g)] for GAIL rewards; "env": [-1/(1-g), 0]
    # DDPGfD
    ddpgfd_mode: str = "bc"  # "bc": BC loss + Q-filter (Nair et al.); "preload": demos in R_B only
    prm_loss_weight: float = 1e-3  # DDPGfD: weight of the actor's Q loss
    aux_loss_weight: float = 1.0 / 128  # DDPGfD: weight of the behaviour-cloning loss
    q_filter_precision: str | None = None  # None: the nets' precision; "fp32": the filter's Q values in fp32
    # GAIL reward and schedules
    gail_mix: str = "paper"  # "paper": (1-d) r + d D; "add": r + d D (authors' code)
    delta_schedule: str = "linear"  # linear | success | constant
    delta_start: float = 0.5  # GAIL reward weight delta at the start
    delta_end: float = 0.0  # delta at the end of the annealing
    expert_fraction_schedule: str = "linear"  # share of R_E in a policy batch: linear | success | constant
    expert_fraction_start: float = 0.5  # R_E's batch share at the start
    expert_fraction_end: float = 0.0  # R_E's batch share at the end of the annealing
    anneal_epochs: int | None = None  # None: the run's epochs (resolved when the run starts)
    expert_fraction_floor: str = "blend"  # "blend": 0.5 annealed toward R_E's share of R_E u R_B; "union"; "none"
    # self-adaptive expert buffer
    c_comb: float | None = None  # None: 0.02 position goals, 0.25 rotation goals
    expert_cap_factor: int = 20  # R_E FIFO cap = factor x demos ...
    expert_cap: int | None = None  # ... unless given (authors' hand runs: 10000 for 400 demos)
    require_final_success: bool = False  # authors' code: success at the last step
    trivial_return: float | None = None  # authors' code: -2 (returns >= it stay out of R_E)
    # running
    device: str = "cpu"  # "cpu", "cuda", "auto"
    torch_threads: int | None = None  # torch CPU threads (None: torch's default)
    env_workers: int | str = "auto"  # collect in N worker processes (0: this one; auto: learner.cores); same episodes
    phase_threads: str = "auto"  # "auto": each update phase at its faster of 1 and all threads (learner.cores)
    progress: bool = True  # a progress line an epoch on stderr
    extra: dict = field(default_factory=dict)  # free-form notes (e.g. the demo count); replaced, never edited

    @property
    def algorithm(self) -> Algo:
        return Algo(self.algo)

    def validate(self) -> TrainConfig:
        choices = {
            "algo": ALGOS, "target_update": ("cycle", "batch"), "q_clip": ("auto", "env"),
            "ddpgfd_mode": ("bc", "preload"), "gail_mix": ("paper", "add"),
            "delta_schedule": ("linear", "success", "constant"),
            "expert_fraction_schedule": ("linear", "success", "constant"),
            "expert_fraction_floor": ("blend", "union", "none"), "device": ("cpu", "cuda", "auto"),
            "precision": PRECISIONS,
            "q_filter_precision": (None, *PRECISIONS), "phase_threads": ("auto", "fixed"),
        }  # fmt: skip
        for name, allowed in choices.items():
            check_choice(name, getattr(self, name), allowed)
        for name, (kind, lo, hi, optional) in RANGES.items():
            check_range(name, getattr(self, name), kind, lo, hi, optional)
        for name, kinds in _TYPES.items():
            value = getattr(self, name)
            if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
                want = " or ".join("None" if k is type(None) else k.__name__ for k in kinds)
                raise ValueError(f"{name}={value!r} must be {want}")
        workers = self.env_workers
        if workers != "auto" and (not isinstance(workers, int) or isinstance(workers, bool)
                                  or not 0 <= workers <= self.num_envs):  # fmt: skip
            raise ValueError(f"env_workers={workers!r} must be auto or 0 to num_envs ({self.num_envs})")
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """A stored config (config.json, a checkpoint's), validated: anything malformed is one ValueError."""
        if not isinstance(d, dict):
            raise ValueError(f"a run configuration is a JSON object, not a {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown config field(s): {', '.join(sorted(map(str, unknown)))}")
        return cls(**d).validate()


PRESETS: dict[str, dict] = {
    "paper": {},
    "cpu": dict(
        n_cycles=10,
        episodes_per_cycle=4,
        num_envs=4,
        n_batches=40,
        batch_size=256,
        disc_batches=10,
        disc_batch_size=256,
        n_test_episodes=10,
        layers=3,
    ),  # fmt: skip
    "smoke": dict(
        epochs=2,
        n_cycles=2,
        episodes_per_cycle=2,
        num_envs=2,
        n_batches=2,
        batch_size=16,
        disc_batches=2,
        disc_batch_size=16,
        n_test_episodes=2,
        hidden=16,
        layers=2,
        buffer_size=10_000,
        progress=False,
    ),  # fmt: skip
}

AUTHORS_OPTIONS: dict = dict(
    layers=3, delta_schedule="success", expert_fraction_schedule="success", gail_mix="add", q_clip="env",
    ddpgfd_mode="preload", require_final_success=True, trivial_return=-2.0,
)  # fmt: skip
"""The authors' public code where it differs from the paper's text (its settings file and training loop)."""


def make_config(preset: str = "paper", **overrides) -> TrainConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; available: {', '.join(PRESETS)}")
    values = {**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}}
    return TrainConfig.from_dict({"preset": preset, **values}).validate()


def parse_override(text: str) -> tuple[str, object]:
    """'FIELD=VALUE' -> (field, typed value) using the field's declared default type."""
    if "=" not in text:
        raise ValueError(f"--set needs FIELD=VALUE, got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip().replace("-", "_")
    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    if key not in fields:
        raise ValueError(f"unknown config field {key!r}")
    default = getattr(TrainConfig(), key)
    if raw.lower() in ("none", "null"):
        return key, None
    if key == "env_workers":
        return key, raw.lower() if raw.lower() == "auto" else int(raw)
    if isinstance(default, bool):
        if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise ValueError(f"{key} needs true or false, got {raw!r}")
        return key, raw.lower() in ("true", "1", "yes")
    if isinstance(default, int) or key in ("anneal_epochs", "expert_cap", "torch_threads"):
        return key, int(raw)
    if isinstance(default, float) or key in ("c_comb", "trivial_return"):
        return key, float(raw)
    return key, raw


def settings() -> list[tuple[str, str, str, str]]:
    """(field, type, default, meaning) for every TrainConfig field, in declaration order. The meaning is the
    field's own comment in this file (the dataclass source, read with `ast` and `tokenize`), so the table
    cannot drift from the code: one place says what a setting means."""
    import ast
    import inspect
    import io
    import tokenize

    source = inspect.getsource(TrainConfig)
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    rows = []
    defaults = {f.name: f for f in dataclasses.fields(TrainConfig)}
    for node in ast.parse(source).body[0].body:
        if not isinstance(node, ast.AnnAssign) or not isinstance(node.target, ast.Name):
            continue
        name = node.target.id
        meaning = comments.get(node.lineno, "")
        f = defaults[name]
        if f.default is not dataclasses.MISSING:
            default = repr(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default = repr(f.default_factory())
        else:
            default = "(required)"
        rows.append((name, ast.unparse(node.annotation), default, meaning))
    return rows


def settings_table() -> str:
    """`sagail train --list-settings`: one line a setting; override any with `--set FIELD=VALUE`."""
    rows = settings()
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    head = f"{'field':<{w[0]}}  {'type':<{w[1]}}  {'default':<{w[2]}}  meaning"
    body = [f"{n:<{w[0]}}  {t:<{w[1]}}  {d:<{w[2]}}  {m}".rstrip() for n, t, d, m in rows]
    return "\n".join([head, *body, "", "override with --set FIELD=VALUE; presets: " + ", ".join(PRESETS)])
