"""``sofgan sweep``: a grid of trainings, evaluations and simulations on Ray (`learned.apps.sweep`)."""
from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

from learned.cli._common import CommandError


def add_parser(sub) -> argparse.ArgumentParser:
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
    return sw


def run(args: argparse.Namespace) -> int:
    from learned.apps.sweep.grid import load_grid
    from learned.apps.sweep.runner import is_done
    from learned.apps.sweep.table import load_archive, write_table

    grid = load_grid(args.grid)
    archive = load_archive(*args.archive)
    sweep_dir = Path(args.root) / grid.name
    if args.dry_run:
        for job in grid.jobs:
            state = "done" if is_done(job, sweep_dir) else "archived" if job.key in archive else "to run"
            print(f"{job.kind:<8} {job.name:<40} {state:<8} {job.folder(sweep_dir)}")
        return 0
    report = None
    if not args.table_only:
        if importlib.util.find_spec("ray") is None:  # not imported here: Ray reads its settings at import
            raise CommandError("needs Ray; install the 'sweep' extra: pip install -e '.[sweep]'")
        from learned.apps.sweep.runner import run_sweep

        report = run_sweep(grid, sweep_dir, address=args.address, num_cpus=args.num_cpus,
                           progress=not args.no_progress, archived=set(archive))
    js, md = write_table(grid, sweep_dir, args.table_dir, archive)
    print(f"table: {md} ({js})")
    if report is not None and report.count("failed") + report.count("skipped"):
        return 1
    return 0
