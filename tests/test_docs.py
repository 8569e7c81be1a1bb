"""The runnable example of docs/predictor.md runs as written and prints what its comments say; docs/results.md
shows the sweep's table as the sweep wrote it."""
from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "predictor.md"


def test_predictor_doc_example_runs_and_prints_what_it_says():
    pytest.importorskip("torch")
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, str(DOC), "exec"), {})
    promised = [line.split("# ", 1)[1].strip() for line in code.splitlines() if line.startswith("print(")]
    assert printed.getvalue().strip().splitlines() == promised


def test_results_md_shows_the_table_the_sweep_wrote() -> None:
    """docs/results.md's seeds and ablations tables are `sofgan sweep bench/sweeps/accuracy.toml`'s table.md,
    and that file is what `learned.apps.sweep.table` makes of the job results saved beside it."""
    import json

    from learned.apps.sweep.table import build_table, to_markdown

    folder = ROOT / "docs" / "experiments" / "sweep" / "accuracy"
    table = json.loads((folder / "table.json").read_text(encoding="utf-8"))
    md = (folder / "table.md").read_text(encoding="utf-8")
    assert to_markdown(build_table(table["results"])) == md
    assert md.strip() in (ROOT / "docs" / "results.md").read_text(encoding="utf-8")


def test_verification_doc_example_gets_everybody_out() -> None:
    """docs/verification.md's example (the crowd preset and routes) runs as written and does what it says."""
    code = re.search(r"```python\n(.*?)```", (ROOT / "docs" / "verification.md").read_text(), re.S).group(1)
    scope: dict = {}
    exec(compile(code, "docs/verification.md", "exec"), scope)
    assert len(scope["final"].routes.arrived) == 50 and scope["still_in"][-1] == 0 and len(scope["final"]) == 0
