"""What the subcommands share: their one error type and the ``--data`` option."""
from __future__ import annotations

import argparse
import os
import sys


class CommandError(Exception):
    """A user's mistake that the library cannot name (a command's own arguments): exit status 2."""


def add_data_option(parser: argparse.ArgumentParser) -> None:
    """``--data DIR``: the ETH/UCY folder, passed to the library as its data root (checked by `main`)."""
    parser.add_argument("--data", metavar="DIR",
                        help="ETH/UCY folder of <scene>/<split>/*.txt (default: $SOFGAN_DATA, else the copy "
                             "installed with the package)")


def openmp_threads(threads: int) -> None:
    """Cap OpenMP and MKL at ``threads`` before torch loads (unless the caller's environment says otherwise).

    The command owns its process, so it may: ``torch.set_num_threads`` alone left an OpenMP worker spinning
    beside a one-thread training here, and two such trainings on the 2-core VM ran stage 1 in 19 min instead
    of 1 min (docs/training.md). The variables are read once, when torch loads, so they are set before."""
    if "torch" not in sys.modules:
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, str(threads))
