"""The `sofgan` console command: one module a subcommand, each a thin shell over the library.

Every subcommand module has ``add_parser(subparsers)`` (its options) and ``run(args) -> int`` (what it does,
by calling the library). This package is the only one that parses arguments, and `main` handles the errors
of all subcommands in one place: a ValueError (bad input, named by the library) and a missing optional
dependency become one ``sofgan <command>: error: ...`` line and exit status 2.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from learned.cli import demo, evaluate, features, ros, scenes, simulate, sweep, train
from learned.cli._common import CommandError

SUBCOMMANDS = (demo, simulate, evaluate, train, sweep, ros, scenes, features)

EXTRAS = {"torch": "the 'learned' extra: pip install -e '.[learned]'",
          "ray": "the 'sweep' extra: pip install -e '.[sweep]'"}
"""What to install for a missing module (the import error's top-level name)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sofgan", description="The social force engine and the SoFGAN predictor: "
                                     "demo, simulation, ETH/UCY evaluation, training, sweeps and a ROS node.")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub).set_defaults(run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        data = getattr(args, "data", None)
        if data is not None and not Path(data).expanduser().is_dir():
            raise CommandError(f"no ETH/UCY data folder {data} (given by --data)")
        return args.run(args)
    except (ValueError, CommandError) as exc:
        print(f"sofgan {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        missing = (exc.name or "").partition(".")[0]
        if missing not in EXTRAS:
            raise
        print(f"sofgan {args.command}: error: needs {missing} ({exc}); install {EXTRAS[missing]}", file=sys.stderr)
        return 2
