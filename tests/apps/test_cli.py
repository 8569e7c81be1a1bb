"""The `sofgan` command (learned/cli/): every subcommand's help, and the one place that turns the library's
errors into a message and exit status 2."""
from __future__ import annotations

import argparse

import pytest

from learned import cli
from learned.cli import main


@pytest.mark.parametrize("module", cli.SUBCOMMANDS, ids=lambda m: m.__name__.rsplit(".", 1)[-1])
def test_every_subcommand_has_a_help(module, capsys: pytest.CaptureFixture) -> None:
    name = module.__name__.rsplit(".", 1)[-1]
    with pytest.raises(SystemExit) as stop:
        main([name, "--help"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: sofgan {name}")


def _command(monkeypatch: pytest.MonkeyPatch, error: BaseException):
    """`main` with the demo subcommand's work replaced by one that raises ``error``."""
    def run(args: argparse.Namespace) -> int:
        raise error

    monkeypatch.setattr(cli.demo, "run", run)
    return lambda: main(["demo"])


def test_a_library_error_is_one_line_and_status_2(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture) -> None:
    assert _command(monkeypatch, ValueError("frames must be >= 1, got 0"))() == 2
    assert capsys.readouterr().err == "sofgan demo: error: frames must be >= 1, got 0\n"


def test_a_missing_extra_names_what_to_install(monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture) -> None:
    assert _command(monkeypatch, ModuleNotFoundError("No module named 'torch'", name="torch"))() == 2
    err = capsys.readouterr().err
    assert err.startswith("sofgan demo: error: needs torch") and "pip install -e '.[learned]'" in err


def test_other_import_errors_are_not_hidden(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ModuleNotFoundError):  # a bug, not a missing extra: the traceback stays
        _command(monkeypatch, ModuleNotFoundError("No module named 'learned.nowhere'", name="learned.nowhere"))()
