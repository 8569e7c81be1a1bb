"""The main job runs end to end and reports what happened."""
from __future__ import annotations

from learned.cli import main


def test_demo_writes_its_picture_and_moves_the_crowd(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--agents", "20", "--seconds", "6"]) == 0
    png = tmp_path / "trajectories.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "20 people and 1 robot" in out and "120 steps" in out
