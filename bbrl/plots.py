"""Static figures (matplotlib): the benchmark tasks with their solutions, training statistics.

``python -m bbrl.plots benchmark --out outputs/reference/benchmark_tasks.png`` renders the
15 tasks with their known solutions into one picture, like the paper's Figure 1 (right).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from bbrl import geometry as geo  # noqa: E402
from bbrl.geometry import Block  # noqa: E402
from bbrl.tasks import Task  # noqa: E402

SHAPE_COLOURS = {"square": "#4C72B0", "trapezoid": "#DD8452"}
OBSTACLE_COLOUR = "#555555"
TARGET_COLOUR = "#C44E52"


def draw_assembly(ax, task: Task, blocks: Sequence[Block] = (), title: str | None = None, numbers: bool = True) -> None:
    """Draw a task (space, floor, obstacles, targets) and placed blocks on a matplotlib axis."""
    ax.set_xlim(geo.X_MIN, geo.X_MAX)
    ax.set_ylim(geo.Z_MIN - 0.3, geo.Z_MAX)
    ax.set_aspect("equal")
    ax.axhline(0.0, color="black", lw=1.5)
    for o in task.obstacles:
        h = o.size / 2
        ax.add_patch(Rectangle((o.x - h, o.z - h), o.size, o.size, color=OBSTACLE_COLOUR, hatch="///", alpha=0.6))
    for i, b in enumerate(blocks):
        poly = b.polygon
        ax.add_patch(MplPolygon(poly, closed=True, fc=SHAPE_COLOURS[b.shape], ec="black", lw=0.8, alpha=0.9))
        if numbers:
            c = geo.polygon_centroid(poly)
            ax.text(c[0], c[1], str(i + 1), ha="center", va="center", fontsize=6, color="white")
    t = task.target_array
    ax.plot(t[:, 0], t[:, 1], "*", color=TARGET_COLOUR, ms=9, mec="black", mew=0.5, zorder=5)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


def benchmark_figure(tasks: Sequence[Task], solutions: dict[str, list[Block]], out: Path, cols: int = 5) -> Path:
    """All tasks with their solutions in a grid; returns the written path."""
    rows = (len(tasks) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.5 * rows))
    for ax, task in zip(axes.flat, tasks, strict=False):
        blocks = solutions.get(task.name, [])
        draw_assembly(ax, task, blocks, f"{task.name} ({len(blocks)} blocks)")
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def training_statistics(metrics: Sequence[dict[str, float]], out: Path, title: str | None = None) -> Path:
    """The paper's episode-statistics figure: solved tasks, mean return, mean blocks against episode.

    The solved-task panel also shows the solutions whose structure stands in the engine.
    """
    ep = [m["episode"] for m in metrics]
    panels = [
        ("train/solved_tasks", "solved tasks"),
        ("train/mean_return", "average return"),
        ("train/mean_blocks", "average blocks per task"),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.0))
    for ax, (key, label) in zip(axes, panels, strict=True):
        ax.plot(ep, [m[key] for m in metrics], "-o", ms=2.5, lw=1.2, label="targets reached")
        ax.set_xlabel("episode")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if "train/solved_standing" in metrics[0]:
        axes[0].plot(ep, [m["train/solved_standing"] for m in metrics], "-s", ms=2.0, lw=1.0,
                     label="... and standing in the engine")  # fmt: skip
        axes[0].legend(fontsize=7, loc="lower right")
    n_tasks = metrics[0].get("train/n_tasks")
    if n_tasks:
        axes[0].set_ylim(0, n_tasks + 0.5)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Render figures.")
    sub = ap.add_subparsers(dest="what", required=True)
    b = sub.add_parser("benchmark", help="the 15 tasks with their known solutions")
    b.add_argument("--out", type=Path, default=Path("outputs/reference/benchmark_tasks.png"))
    args = ap.parse_args(argv)
    if args.what == "benchmark":
        from bbrl.tasks import KNOWN_SOLUTIONS, benchmark, load_known_solutions

        sols = load_known_solutions() if KNOWN_SOLUTIONS.exists() else {}
        print(benchmark_figure(benchmark(), sols, args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
