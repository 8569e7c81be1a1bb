"""The runnable example of docs/predictor.md runs as written and prints what its comments say."""
from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "predictor.md"


def test_predictor_doc_example_runs_and_prints_what_it_says():
    pytest.importorskip("torch")
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, str(DOC), "exec"), {})
    promised = [line.split("# ", 1)[1].strip() for line in code.splitlines() if line.startswith("print(")]
    assert printed.getvalue().strip().splitlines() == promised
