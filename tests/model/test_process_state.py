"""Library calls leave process-wide state as they found it: torch's thread count, matplotlib's backend."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from learned.model.threads import torch_threads


def test_torch_threads_restores_the_count_also_after_an_error() -> None:
    before = torch.get_num_threads()
    other = 1 if before != 1 else 2
    with torch_threads(other):
        assert torch.get_num_threads() == other
    assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError), torch_threads(other):
        raise RuntimeError("inside")
    assert torch.get_num_threads() == before
    with torch_threads(None):
        assert torch.get_num_threads() == before


def test_drawing_the_training_curves_does_not_load_pyplot(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[2]
    code = ("import sys, pathlib; from learned.model.train_log import plot_curves; "
            f"plot_curves(pathlib.Path({str(tmp_path)!r}), [{{'epoch': 0, 'val_ade': 1.0, 'val_fde': 2.0, "
            "'val_fade': 1.0, 'val_ffde': 2.0}]); sys.exit(int('matplotlib.pyplot' in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], cwd=root).returncode == 0
    assert (tmp_path / "curves.png").stat().st_size > 0
