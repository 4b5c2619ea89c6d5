"""Learning-curve figures: env-step axes and PNGs written atomically (the trainer's curve, `compare`)."""

from __future__ import annotations

import io
from pathlib import Path

from shadowhand_env.files import atomic_write


def steps_label(x: float, _pos=None) -> str:
    """An env-step tick as 200k / 1.2M: raw counts run together once a run passes a few hundred thousand steps."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if abs(x) >= 1e3 else f"{x:g}"


def steps_axis(ax) -> None:
    """Label the x axis of an env-step plot in steps, ticks as `steps_label` writes them."""
    from matplotlib.ticker import FuncFormatter

    ax.set_xlabel("env steps")
    ax.xaxis.set_major_formatter(FuncFormatter(steps_label))


def save_figure(fig, path: Path) -> None:
    """A matplotlib figure as PNG, written atomically, and closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write(Path(path), buf.getvalue())


def plot_learning_curve(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    ax.plot([float(r["env_steps"]) for r in rows], [float(r["success_rate"]) for r in rows], marker="o", ms=3)
    ax.set(ylabel="success rate", ylim=(-0.02, 1.02), title=title)
    steps_axis(ax)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
