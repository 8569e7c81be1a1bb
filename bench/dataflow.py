"""The picture of docs/architecture.md: how data travels through the predictor, one box a stage, each with
the module that makes it and the object it hands on.

    python -m bench.dataflow [--out docs/dataflow.png]
"""
from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (title, what it is, the module that makes it) in the order the data travels.
STAGES = (
    ("frames", "Windows (a split, with its scene)\nor a tracker's frames", "protocol.data\nruntime.online"),
    ("features", "Features: X_rel, R_p, f_goal, ...\n(the engine's forces)", "features.inputs\n(.dataset, .tracks)"),
    ("batch", "Batch (float32 tensors)", "model.batching\nBatch.from_features"),
    ("model", "Generator + CVAE goals,\nSamplingOptions passed whole", "model.sampling\nruntime.inference"),
    ("samples", "k futures [k, P, 12, 2]\nPredictionResult", "model.forecast\nruntime.predictor"),
)
SINKS = (
    ("metrics", "mADE/mFDE, %c, JSON\n(model.models.Evaluation)", "protocol.evaluate"),
    ("ROS messages", "PoseArray, People, markers,\nexact stamps", "apps.ros"),
)


def draw(out: Path) -> Path:
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    fig = Figure(figsize=(14, 4.6))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 14)
    ax.set_ylim(0, 4.6)
    ax.axis("off")
    w, h = 2.1, 1.5

    def box(x: float, y: float, title: str, body: str, module: str, colour: str) -> None:
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc=colour, ec="0.3"))
        ax.text(x + w / 2, y + h - 0.22, title, ha="center", va="center", fontsize=11, weight="bold")
        ax.text(x + w / 2, y + h / 2 - 0.05, body, ha="center", va="center", fontsize=8)
        ax.text(x + w / 2, y + 0.2, module, ha="center", va="center", fontsize=7.5, family="monospace",
                color="0.25")

    def arrow(x0: float, y0: float, x1: float, y1: float) -> None:
        ax.add_patch(FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=14, color="0.3"))

    y = 2.6
    xs = [0.2 + i * 2.45 for i in range(len(STAGES))]
    for x, (title, body, module) in zip(xs, STAGES):
        box(x, y, title, body, module, "#dbe9f6")
    for a, b in zip(xs, xs[1:]):
        arrow(a + w + 0.05, y + h / 2, b - 0.05, y + h / 2)
    last = xs[-1]
    for i, (title, body, module) in enumerate(SINKS):
        x = last - 2.45 + i * 2.45 * 1.0 + 1.2
        box(x, 0.35, title, body, module, "#e3f1df")
        arrow(last + w / 2, y - 0.05, x + w / 2, 0.35 + h + 0.05)
    ax.text(0.2, 4.45, "learned/: frames -> features -> batch -> model -> samples -> metrics / ROS messages "
            "(sfm computes the forces; module paths below learned.)", fontsize=9, va="top")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "dataflow.png"))
    print(draw(Path(ap.parse_args(argv).out)))


if __name__ == "__main__":
    main()
