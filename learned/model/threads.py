"""torch's thread count for the length of one library call, so that the caller's setting survives it."""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import torch


@contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """``torch.set_num_threads(threads)`` inside the block, the previous count restored after it (None:
    leave it alone). The count is process-wide for torch's intra-op pool, so library code that wants its
    own (training, evaluation) sets it here rather than leaving it changed."""
    with ExitStack() as restore:
        if threads is not None:
            restore.callback(torch.set_num_threads, torch.get_num_threads())
            torch.set_num_threads(threads)
        yield
