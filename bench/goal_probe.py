"""Does a trained generator use its noise and its CVAE goals? (a diagnosis, docs/training.md)

For one split's test pedestrians and 20 direct samples it prints: the mean single-sample ADE and the
best-of-20 ADE (agent mode), the spread of the end points, the same with the ground-truth goal fed instead of
the CVAE's, and how far the predicted end points move when every goal is moved 3 m along x. A generator that
follows its goals moves its end points by about 3 m; one that ignores them by about 0.

    python -m bench.goal_probe [--weights learned/weights/zara1] [--scene zara1] [--threads 2]
"""
from __future__ import annotations

import argparse

import torch

from learned.model.batching import WindowSet
from learned.model.checkpoint import load_generator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default="learned/weights/zara1")
    ap.add_argument("--scene", default="zara1")
    ap.add_argument("--split", default="test")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    G = load_generator(args.weights).eval()
    if G.cvae is None:
        raise SystemExit("this generator has no CVAE goal input")
    data = WindowSet.from_split(args.scene, args.split)
    b = data.peds(0, data.num_peds)
    gen = torch.Generator().manual_seed(0)

    def ade(traj: torch.Tensor) -> torch.Tensor:  # [k, P]
        return torch.linalg.vector_norm(traj - b.future[None], dim=-1).mean(-1)

    def report(name: str, traj: torch.Tensor) -> None:
        e = ade(traj)
        spread = traj[:, :, -1].std(0).norm(dim=-1).mean()
        print(f"{name:28s} single-sample ADE {e.mean():.3f} m, best-of-20 ADE {e.min(0).values.mean():.3f} m, "
              f"end-point spread {spread:.3f} m")

    with torch.no_grad():
        out = G(b, 20, gen, posterior=False)
        report("CVAE prior goals", out.traj)
        best_goal = (out.goals - b.g_r_GT).norm(dim=-1).min(0).values.mean()
        print(f"{'':28s} best-of-20 goal error {best_goal:.3f} m")
        truth = b.g_r_GT[None].expand(20, -1, -1).contiguous()
        noise = G.noise(20, b.num_peds, gen, b.X_rel, b.window_of)
        at_truth = G.run(b, truth, noise)
        report("ground-truth goals", at_truth.traj)
        moved = G.run(b, truth + torch.tensor([3.0, 0.0]), noise)
        shift = (moved.traj[:, :, -1] - at_truth.traj[:, :, -1]).mean((0, 1))
        print(f"goals moved by (3, 0) m: end points moved by ({shift[0]:.2f}, {shift[1]:.2f}) m")


if __name__ == "__main__":
    main()
