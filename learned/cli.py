"""The `sofgan` console command. This is the only module that parses arguments."""
from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Callable

from learned.protocol.data import SCENES  # pure NumPy and cheap; the evaluation stack loads only when run

if TYPE_CHECKING:
    from learned.protocol.evaluate import ForecastFn


def _use_data(args: argparse.Namespace) -> None:
    """``--data DIR`` is ``SOFGAN_DATA=DIR`` for everything the command runs (`learned.protocol.data.data_root`)."""
    import os
    from pathlib import Path

    if getattr(args, "data", None):
        if not Path(args.data).expanduser().is_dir():
            print(f"sofgan {args.command}: error: no ETH/UCY data folder {args.data} (given by --data)",
                  file=sys.stderr)
            sys.exit(2)
        os.environ["SOFGAN_DATA"] = args.data


def _add_data_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", metavar="DIR",
                        help="ETH/UCY folder of <scene>/<split>/*.txt (default: $SOFGAN_DATA, else the copy "
                             "installed with the package)")


def _cmd_demo(args: argparse.Namespace) -> int:
    _use_data(args)
    try:
        from learned.apps.replay import run_replay
    except ImportError as exc:
        print(f"sofgan demo: error: the predictor needs torch ({exc}); install the 'learned' extra: "
              "pip install -e '.[learned]'", file=sys.stderr)
        return 2
    try:
        run_replay(args.out, scene=args.scene, weights=args.weights, frames=args.frames, samples=args.samples,
                   sampling=args.sampling, threads=args.threads, precision=args.precision, seed=args.seed,
                   gif_frames=args.gif_frames, progress=args.progress)
    except ValueError as exc:
        print(f"sofgan demo: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    if args.scenario is None:
        from learned.apps.engine_demo import run_demo

        run_demo(out_dir=args.out, n_agents=args.agents, seconds=args.seconds, seed=args.seed)
        return 0
    import time

    import sfm
    from sfm.verification import SCENARIOS

    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    params = sfm.Params() if args.paper else sfm.Params.crowd()
    failed = 0
    for name in names:
        t0 = time.perf_counter()
        check = SCENARIOS[name](params, args.dt, args.seed)
        print(f"{check.line()}  [{time.perf_counter() - t0:.1f} s]", flush=True)
        failed += not check.passed
    return 1 if failed else 0


def _cvm_s(args: argparse.Namespace) -> ForecastFn:
    from learned.protocol.evaluate import cvm_s_forecast

    return cvm_s_forecast


def _cvm(args: argparse.Namespace) -> ForecastFn:
    from learned.protocol.evaluate import cvm_forecast

    return cvm_forecast


def _gt(args: argparse.Namespace) -> ForecastFn:
    from learned.protocol.evaluate import ground_truth_forecast

    return ground_truth_forecast


def _trained(output: str, path: str) -> Callable[[argparse.Namespace], ForecastFn]:
    def factory(args: argparse.Namespace) -> ForecastFn:
        from learned.model.forecast import make_forecast  # torch: only when a trained model is chosen

        return make_forecast(output, weights=args.weights, method=args.sampling, n_candidates=args.candidates,
                             threads=args.threads, bf16_candidates=args.bf16_candidates,
                             kmeans_mode=args.kmeans_mode, goal_source=args.goals, path=path)

    return factory


EVALUATION_MODELS: dict[str, Callable[[argparse.Namespace], ForecastFn]] = {
    "cvm-s": _cvm_s,
    "cvm": _cvm,
    "gt": _gt,
    "sofgan": _trained("traj", "generator"),
    "fsofgan": _trained("ftraj", "generator"),
    "goal-ca": _trained("traj", "baseline"),  # the constant-acceleration path to the model's goals
}
"""``sofgan evaluate --model NAME``: the factory of each name's forecast function, called only for the chosen
one (the trained models need torch)."""
TRAINED_MODELS = ("sofgan", "fsofgan", "goal-ca")


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import json
    import time

    from learned.protocol.evaluate import evaluate, format_tables

    t0 = time.perf_counter()
    _use_data(args)
    if args.model not in EVALUATION_MODELS:
        print(f"sofgan evaluate: error: unknown model {args.model!r}; choose from {', '.join(EVALUATION_MODELS)}",
              file=sys.stderr)
        return 2
    if args.model in TRAINED_MODELS:
        _openmp_threads(args.threads)
    try:
        forecast = EVALUATION_MODELS[args.model](args)
    except ImportError as exc:
        print(f"sofgan evaluate: error: the SoFGAN predictors need torch ({exc}); "
              "install the 'learned' extra: pip install -e '.[learned]'", file=sys.stderr)
        return 2
    try:
        result = evaluate(
            forecast,
            samples=args.samples,
            scenes=tuple(args.scenes),
            min_peds=args.min_peds,
            seed=args.seed,
            progress=not args.no_progress,
            save_trajectories=args.save_trajectories,
            name=args.model,
        )
    except ValueError as exc:
        print(f"sofgan evaluate: error: {exc}", file=sys.stderr)
        return 2
    if args.model in TRAINED_MODELS:
        result["sampling"] = {"method": args.sampling, "candidates": args.candidates,
                              "kmeans_mode": args.kmeans_mode, "goals": args.goals}
        if args.goals != "prior":
            result["model"] = f"{result['model']} oracle-{args.goals}"
    elapsed = time.perf_counter() - t0
    print(format_tables(result), end="")
    print(f"\n{result['model']}, k = {result['samples']}, min_peds = {result['min_peds']}, "
          f"seed = {args.seed}: {elapsed:.1f} s", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")
    return 0


def _openmp_threads(threads: int) -> None:
    """Cap OpenMP and MKL at ``threads`` before torch loads (unless the caller's environment says
    otherwise). ``torch.set_num_threads`` alone left an OpenMP worker spinning beside a one-thread training
    here: two such trainings on the 2-core VM ran stage 1 in 19 min instead of 1 min (docs/training.md)."""
    import os

    if "torch" not in sys.modules:
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, str(threads))


def _cmd_train(args: argparse.Namespace) -> int:
    import dataclasses

    _openmp_threads(args.threads)
    _use_data(args)
    try:
        from learned.model.train import config_from_json, default_out_dir, saved_config, train
    except ImportError as exc:
        print(f"sofgan train: error: training needs torch ({exc}); install the 'learned' extra: "
              "pip install -e '.[learned]'", file=sys.stderr)
        return 2
    variant = args.variant or "sofgan"
    out = args.out or default_out_dir(args.scene, variant)
    try:
        if args.resume and args.config is None and args.variant is None:
            config = saved_config(out)
        else:
            config = config_from_json(args.config, variant)
        if args.epochs is not None:
            config = dataclasses.replace(config, epochs=args.epochs)
        if args.profile:
            from learned.model.train import profile_steps

            r = profile_steps(args.scene, config, steps=args.profile, threads=args.threads, seed=args.seed)
            print(f"{args.scene} ({variant}): {r['steps']} steps of ~{r['mean_peds']:.0f} pedestrians, "
                  f"k = {config.samples}, {r['threads']} threads: step median {r['step_s_median']:.3f} s, "
                  f"mean {r['step_s_mean']:.3f} s, min {r['step_s_min']:.3f} s; {r['steps_per_epoch']} steps "
                  f"per epoch -> ~{r['epoch_s_estimate']:.0f} s + validation {r['validation_s']:.1f} s")
            return 0
        result = train(args.scene, config, out, resume=args.resume, seed=args.seed, threads=args.threads,
                       progress=not args.no_progress, max_steps=args.max_steps, overwrite=args.overwrite,
                       stage=args.stage)
    except ValueError as exc:
        print(f"sofgan train: error: {exc}", file=sys.stderr)
        return 2
    state = "stopped early (resume with --resume)" if result.interrupted else "done"
    score = {"scene": "scene-mode mADE", "agent": "agent-mode mADE", "mean": "mean of scene- and agent-mode mADE"}
    best = (f"best epoch {result.best_epoch}: validation {score[config.select_on]} {result.best_val_ade:.3f} m"
            if result.best_epoch >= 0 else "no epoch finished yet")
    if args.stage == "goal":
        best = "goal module trained (goal_stage.json)"
    print(f"{args.scene}: {state}; {result.epochs_done} epochs, {best}; {result.seconds:.0f} s; {result.out_dir}")
    return 0


def _cmd_scenes(args: argparse.Namespace) -> int:
    try:
        if args.action == "build":
            from learned.apps.scene_build import build

            for f in build(tuple(args.scenes)):
                print(f"{f.path}: {f.shapes} shapes" + (f", {f.dropped} specks dropped" if f.dropped else ""))
        else:
            from learned.apps.scene_pictures import DOCS_SCENES, draw_all

            out = args.out or DOCS_SCENES
            for scene, pct in draw_all(tuple(args.scenes), out, seed=args.seed).items():
                shares = ", ".join(f"{pct[s]:.2f}% outside {s} obstacles" for s in pct)
                print(f"{out}/{scene}.png: {shares}")
    except ValueError as exc:
        print(f"sofgan scenes: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_features(args: argparse.Namespace) -> int:
    import time

    from learned.features.dataset import build_all

    _use_data(args)
    t0 = time.perf_counter()
    try:
        reports = build_all(tuple(args.scenes), tuple(args.splits), obstacles=args.obstacles,
                            min_peds=args.min_peds, cache_dir=args.cache_dir, n_bins=args.bins)
    except ValueError as exc:
        print(f"sofgan features: error: {exc}", file=sys.stderr)
        return 2
    for r in reports:
        print(f"{r.scene:>6} {r.split:<5} {r.num_peds:>6} pedestrian-windows {r.seconds:6.2f} s "
              f"{r.bytes / 1e6:6.1f} MB  {r.path}")
    total = sum(r.bytes for r in reports) / 1e6
    print(f"all: {time.perf_counter() - t0:.1f} s, {total:.1f} MB of cache")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from learned.apps.sweep.grid import load_grid
    from learned.apps.sweep.table import load_archive, write_table

    try:
        grid = load_grid(args.grid)
        archive = load_archive(*args.archive)
    except ValueError as exc:
        print(f"sofgan sweep: error: {exc}", file=sys.stderr)
        return 2
    sweep_dir = Path(args.root) / grid.name
    if args.dry_run:
        from learned.apps.sweep.runner import is_done

        for job in grid.jobs:
            state = "done" if is_done(job, sweep_dir) else "archived" if job.key in archive else "to run"
            print(f"{job.kind:<8} {job.name:<40} {state:<8} {job.folder(sweep_dir)}")
        return 0
    if not args.table_only:
        import importlib.util

        if importlib.util.find_spec("ray") is None:  # not imported here: Ray reads its settings at import
            print("sofgan sweep: error: needs Ray; install the 'sweep' extra: pip install -e '.[sweep]'",
                  file=sys.stderr)
            return 2
        from learned.apps.sweep.runner import run_sweep

        report = run_sweep(grid, sweep_dir, address=args.address, num_cpus=args.num_cpus,
                           progress=not args.no_progress, archived=set(archive))
    js, md = write_table(grid, sweep_dir, args.table_dir, archive)
    print(f"table: {md} ({js})")
    if not args.table_only and report.count("failed") + report.count("skipped"):
        return 1
    return 0


def _ros_install() -> str:
    from learned.apps.ros import DEBIAN_PACKAGES

    return (f"apt-get install -y --no-install-recommends {' '.join(DEBIAN_PACKAGES)}; then run sofgan from a venv "
            "of /usr/bin/python3 made with --system-site-packages (docs/ros.md)")


def _cmd_ros(args: argparse.Namespace) -> int:
    try:
        import rospy  # noqa: F401
        import genpy  # noqa: F401
    except ImportError as exc:
        print(f"sofgan ros: error: needs ROS 1's Python packages ({exc}); on Debian 12: {_ros_install()}",
              file=sys.stderr)
        return 2
    from learned.apps.ros.node import run

    return run(["sofgan", *args.ros_args])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sofgan", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="run the main job: ZARA1's test sequence replayed through the online "
                                       "predictor (latency, mADE/mFDE/%%c, pictures)")
    demo.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    demo.add_argument("--scene", default="zara1", help="test scene to replay, with its shipped weights (default: zara1)")
    demo.add_argument("--weights", metavar="PATH", help="a generator file or folder instead of the shipped weights")
    demo.add_argument("--frames", type=int, help="replay only the first FRAMES frames (default: all)")
    demo.add_argument("--samples", type=int, default=20, help="samples per person (default: 20)")
    demo.add_argument("--sampling", choices=("direct", "kmeans"), default="direct",
                      help="direct (20 generator samples) or kmeans (1000 CVAE goals clustered; default: direct)")
    demo.add_argument("--threads", type=int, default=2, help="CPU threads (default: 2)")
    demo.add_argument("--precision", choices=("auto", "bf16", "fp32", "exact"), default="auto",
                      help="network arithmetic: auto (bf16 on CPUs with AMX/AVX512-BF16, else fp32; default)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    demo.add_argument("--gif-frames", type=int, default=60, help="frames in the animated GIF (default: 60; 0: none)")
    demo.add_argument("--progress", action="store_true", help="show a progress bar")
    _add_data_option(demo)
    demo.set_defaults(func=_cmd_demo)

    from sfm.verification import SCENARIOS  # the engine only (no torch), so --help stays quick

    sim = sub.add_parser("simulate", help="the engine alone: a crowd and a robot crossing a hall with pillars, or "
                                          "a verification scenario of the crowd preset (--scenario)")
    sim.add_argument("--scenario", choices=[*SCENARIOS, "all"],
                     help="run a verification scenario (docs/verification.md) with the crowd preset, print what it "
                          "measured and PASS/FAIL; exit status 1 if one fails")
    sim.add_argument("--dt", type=float, default=0.05, help="--scenario: time step in s (default: 0.05)")
    sim.add_argument("--paper", action="store_true", help="--scenario: the paper's parameters instead of the crowd "
                                                          "preset (to see what the preset changes)")
    sim.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    sim.add_argument("--agents", type=int, default=60, help="number of agents (default: 60)")
    sim.add_argument("--seconds", type=float, default=20.0, help="simulated time in s (default: 20)")
    sim.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    sim.set_defaults(func=_cmd_simulate)

    ev = sub.add_parser("evaluate", help="leave-one-out ETH/UCY evaluation: mADE/mFDE (both modes) and %%c")
    ev.add_argument("--model", default="cvm-s",
                    help="predictor: cvm-s, cvm, gt, sofgan, fsofgan, or goal-ca (the constant-acceleration path "
                         "to the trained model's goals, no generator) (default: cvm-s)")
    ev.add_argument("--samples", type=int, default=20, help="k, samples per pedestrian (default: 20)")
    ev.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"test scenes (default: {' '.join(SCENES)})")
    ev.add_argument("--min-peds", type=int, default=1,
                    help="minimum complete pedestrians per window (default: 1; 2 = Social GAN's loader)")
    ev.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    ev.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.add_argument("--sampling", choices=("kmeans", "direct"), default="kmeans",
                    help="sofgan/fsofgan: kmeans (1000 candidates clustered into k) or direct (default: kmeans)")
    ev.add_argument("--candidates", type=int, default=1000,
                    help="sofgan/fsofgan: candidates clustered by --sampling kmeans (default: 1000)")
    ev.add_argument("--weights", metavar="DIR",
                    help="sofgan/fsofgan: folder of <scene>/generator.safetensors, or one generator file "
                         "(default: learned/weights)")
    ev.add_argument("--threads", type=int, default=2, help="sofgan/fsofgan: torch threads (default: 2)")
    ev.add_argument("--bf16-candidates", action="store_true",
                    help="sofgan/fsofgan with kmeans: CVAE goal candidates in bfloat16 (~2.5x faster on AMX CPUs)")
    ev.add_argument("--kmeans-mode", choices=("pedestrian", "joint", "matched"), default="joint",
                    help="sofgan/fsofgan/goal-ca: 'joint' (default): latents and noise shared per window, k-means "
                         "of a window's goals as one point per draw; 'pedestrian': independent draws, each "
                         "pedestrian's goals clustered alone; 'matched': shared draws, each pedestrian's own "
                         "centres numbered after the joint ones")
    ev.add_argument("--goals", choices=("prior", "posterior", "truth"), default="prior",
                    help="sofgan/fsofgan/goal-ca: goals from the prior (the model, default) or the ORACLES "
                         "posterior q(z|X, g_GT) and the true goal (labelled in the output)")
    ev.add_argument("--save-trajectories", metavar="DIR",
                    help="write every test window (obs, gt, samples) in the Joint-Metrics-Matter layout "
                         "DIR/<scene>/<file>/<last observed frame>/")
    _add_data_option(ev)
    ev.set_defaults(func=_cmd_evaluate)

    tr = sub.add_parser("train", help="train SoFGAN on one leave-one-out split (needs the 'learned' extra)")
    tr.add_argument("--scene", required=True, help=f"test scene of the split: {', '.join(SCENES)}")
    tr.add_argument("--variant", choices=("sofgan", "paper", "wo1", "wo2", "noforce"),
                    help="model variant: sofgan (default: the two-stage recipe of docs/training.md), paper (the "
                         "paper's configuration, one joint stage), wo1 (no CVAE), wo2 (no CVAE, no "
                         "augmentation), noforce (sofgan without the force inputs R_p and F_total_obs)")
    tr.add_argument("--stage", choices=("both", "goal", "generator"), default="both",
                    help="two-stage variants: 'goal' trains only stage 1 (the goal module), 'generator' only "
                         "stage 2 (needs stage 1's result in --out); 'both' (default) trains stage 1, or reuses "
                         "its saved result, then the generator")
    tr.add_argument("--config", metavar="JSON",
                    help="TrainConfig fields as a JSON object or a JSON file, over the variant's defaults, "
                         "e.g. '{\"epochs\": 10, \"generator\": {\"goal_encoding\": \"force\"}}'")
    tr.add_argument("--epochs", type=int, help="number of epochs (overrides the config)")
    tr.add_argument("--out", help="output folder (default: learned/weights/<scene>, "
                                  "learned/weights/<variant>/<scene> for other variants)")
    tr.add_argument("--resume", action="store_true", help="continue the run saved in the output folder")
    tr.add_argument("--overwrite", action="store_true",
                    help="start afresh even if the output folder holds a training state")
    tr.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    tr.add_argument("--threads", type=int, default=2, help="torch threads (default: 2)")
    tr.add_argument("--max-steps", type=int, help="stop after this many steps in total (saving the state)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.add_argument("--profile", type=int, metavar="STEPS",
                    help="only time STEPS training steps (after 3 warm-up steps) and one validation; write nothing")
    _add_data_option(tr)
    tr.set_defaults(func=_cmd_train)

    sw = sub.add_parser("sweep", help="a grid of trainings, evaluations or engine simulations as Ray tasks "
                                      "(docs/sweep.md; needs the 'sweep' extra)")
    sw.add_argument("grid", help="the grid file (TOML; docs/sweep.md)")
    sw.add_argument("--root", default="runs", help="sweeps folder: jobs go to ROOT/<grid name>/ (default: runs)")
    sw.add_argument("--address", help="join this Ray cluster (e.g. 10.0.0.5:6379) instead of starting Ray "
                                      "locally on 127.0.0.1")
    sw.add_argument("--num-cpus", type=int, help="CPUs of the local Ray instance (default: all)")
    sw.add_argument("--table-dir", help="write table.json/table.md here too (default: the sweep folder)")
    sw.add_argument("--archive", action="append", default=[], metavar="TABLE_JSON",
                    help="an earlier table.json whose results stand in for job folders that are gone (same job "
                         "key: not run again, taken into the table); repeatable")
    sw.add_argument("--table-only", action="store_true", help="run nothing: only collect the finished jobs' table")
    sw.add_argument("--dry-run", action="store_true", help="list the jobs, their folders and whether they are done")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar (the per-job lines stay)")
    sw.set_defaults(func=_cmd_sweep)

    ros = sub.add_parser("ros", help="SoFGAN as a ROS 1 node: people_msgs/People in, futures out (docs/ros.md)",
                         description="Subscribes people (people_msgs/People), map (nav_msgs/OccupancyGrid) and odom "
                                     "(nav_msgs/Odometry); publishes ~futures (geometry_msgs/PoseArray), ~people "
                                     "(people_msgs/People) and ~markers (visualization_msgs/MarkerArray). Private "
                                     "parameters: _samples:=20 _sampling:=direct _weights:=zara1 _rate:=0 "
                                     "_frame_id:=map _threads:=2 _seed:=0 _forget_after:=1.0; remap topics as "
                                     f"usual (people:=/tracker/people). Needs ROS 1: {_ros_install()}.")
    ros.add_argument("ros_args", nargs=argparse.REMAINDER, help="ROS remappings and _param:=value settings")
    ros.set_defaults(func=_cmd_ros)

    sc = sub.add_parser("scenes", help="build the scene obstacle files (learned/protocol/assets/scenes) or draw their pictures")
    sc.add_argument("action", choices=("build", "draw"),
                    help="build: obstacles_*.wkt from oracle.png/H_sgan.txt/map.xml; draw: docs/scenes/*.png")
    sc.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"scenes (default: {' '.join(SCENES)})")
    sc.add_argument("--out", help="draw: output folder (default: docs/scenes)")
    sc.add_argument("--seed", type=int, default=0, help="draw: seed of the sampled tracks (default: 0)")
    sc.set_defaults(func=_cmd_scenes)

    ft = sub.add_parser("features", help="build (or check) the cached SoFGAN input features of every split")
    ft.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"scenes (default: {' '.join(SCENES)})")
    ft.add_argument("--splits", nargs="+", default=["train", "val", "test"], metavar="SPLIT",
                    help="splits (default: train val test)")
    ft.add_argument("--obstacles", choices=("mask", "map", "none"), default="mask",
                    help="scene obstacles: mask (oracle.png), map (map.xml for ETH/HOTEL), none (default: mask)")
    ft.add_argument("--min-peds", type=int, default=1, help="minimum complete pedestrians per window (default: 1)")
    ft.add_argument("--bins", type=int, default=4, help="M, angle bins (default: 4)")
    ft.add_argument("--cache-dir", help="cache folder (default: .cache/features in the repository)")
    _add_data_option(ft)
    ft.set_defaults(func=_cmd_features)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
