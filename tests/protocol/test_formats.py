"""Social-GAN txt and TrajNet++ ndjson readers and writers."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from learned.protocol import data as D
from learned.protocol import formats as F

REPO_DATA = Path(__file__).resolve().parents[2] / "learned" / "protocol" / "assets" / "eth_ucy"
TEST_FILES = [
    "eth/test/biwi_eth.txt",
    "hotel/test/biwi_hotel.txt",
    "zara1/test/crowds_zara01.txt",
    "zara2/test/crowds_zara02.txt",
    "univ/test/students003.txt",
]


# ------------------------------------------------------------------------------------ SGAN txt
@pytest.mark.parametrize("name", TEST_FILES)
def test_sgan_txt_round_trip_on_real_files(tmp_path: Path, name: str) -> None:
    rows = F.read_sgan_txt(REPO_DATA / name)
    out = tmp_path / "copy.txt"
    F.write_sgan_txt(out, rows)
    back = F.read_sgan_txt(out)
    assert back.dtype == np.float64 and np.array_equal(back, rows)
    # Line for line, every value parses to the same float as the original text.
    original = (REPO_DATA / name).read_text().splitlines()
    written = out.read_text().splitlines()
    assert len(written) == len(original)
    for a, b in zip(original[:50], written[:50]):
        assert [float(v) for v in a.split("\t")] == [float(v) for v in b.split("\t")]
        assert b.count("\t") == 3


def test_sgan_txt_writer_format(tmp_path: Path) -> None:
    out = tmp_path / "w.txt"
    F.write_sgan_txt(out, np.array([[780, 1, 8.46, 3.59], [790, 12, 0.1 + 0.2, -1e-5]]))
    assert out.read_bytes() == b"780.0\t1.0\t8.46\t3.59\n790.0\t12.0\t0.30000000000000004\t-1e-05\n"
    with pytest.raises(ValueError, match="NaN or inf at row 0"):
        F.write_sgan_txt(out, np.array([[0, 1, np.nan, 0]]))


# ----------------------------------------------------------------------------------- TrajNet++
HAND_WRITTEN = """\
{"scene": {"id": 0, "p": 3, "s": 100, "e": 290, "fps": 2.5, "tag": [2, []]}}
{"scene": {"id": 1, "p": 4, "s": 110, "e": 300}}
{"track": {"f": 100, "p": 3, "x": 1.25, "y": -0.5}}
{"track": {"f": 100, "p": 4, "x": 2, "y": 7.75}}

{"track": {"f": 110, "p": 3, "x": 1.5, "y": -0.25}}
"""


def test_trajnet_reads_hand_written_lines(tmp_path: Path) -> None:
    path = tmp_path / "hand.ndjson"
    path.write_text(HAND_WRITTEN)
    rows, scenes = F.read_trajnet_ndjson(path)
    assert rows.tolist() == [[100, 3, 1.25, -0.5], [100, 4, 2.0, 7.75], [110, 3, 1.5, -0.25]]
    assert scenes == [
        F.TrajnetScene(id=0, p=3, s=100, e=290, fps=2.5, tag=[2, []]),
        F.TrajnetScene(id=1, p=4, s=110, e=300, fps=None, tag=None),
    ]


@pytest.mark.parametrize(
    "line, message",
    [
        ('{"track": {"f": 1, "p": 2, "x": 1.0}}', r"line 2: missing field 'y'"),
        ('{"track": {"f": 1.5, "p": 2, "x": 1.0, "y": 0}}', r"line 2: field 'f' must be an integer"),
        ('{"track": {"f": 1, "p": 2, "x": "a", "y": 0}}', r"line 2: field 'x' must be a finite number"),
        ('{"track": {"f": 0, "p": 1, "x": 5, "y": 6}}', r"line 2: frame 0 ped 1 already given on line 1"),
        ('{"track": {"f": 1, "p": 1, "x": 5, "y": 6, "prediction_number": 0, "scene_id": 3}}',
         r"line 2: track has 'prediction_number'"),
        ('{"scene": {"id": 0, "p": 1, "s": 0}}', r"line 2: missing field 'e'"),
        ('{"frame": 3}', r"line 2: expected a 'scene' or 'track' object"),
        ('{"track": {"f": 1,', r"line 2: invalid JSON"),
    ],
)
def test_trajnet_errors_name_file_and_line(tmp_path: Path, line: str, message: str) -> None:
    path = tmp_path / "bad.ndjson"
    path.write_text('{"track": {"f": 0, "p": 1, "x": 0.0, "y": 0.0}}\n' + line + "\n")
    with pytest.raises(ValueError, match=r"bad\.ndjson: " + message):
        F.read_trajnet_ndjson(path)


def test_trajnet_write_read_gives_back_the_same_windows(tmp_path: Path) -> None:
    w = D.load_split("zara1", "test")
    path = tmp_path / "zara1.ndjson"
    F.write_trajnet_ndjson(path, w)
    rows, scenes = F.read_trajnet_ndjson(path)
    # Tracks: every raw row of the file, positions rounded like the windows.
    raw = F.read_sgan_txt(REPO_DATA / "zara1/test/crowds_zara01.txt")
    assert len(rows) == len(raw) == 5153
    raw = raw[np.lexsort((raw[:, 1], raw[:, 0]))]
    assert np.array_equal(rows[:, :2], raw[:, :2])
    assert np.array_equal(rows[:, 2:], np.round(raw[:, 2:], 4))
    # Scenes: one per pedestrian-window, that pedestrian primary, over the window's frames.
    assert len(scenes) == 2356 and [s.id for s in scenes] == list(range(2356))
    win = w.window_of
    assert [s.p for s in scenes] == w.ped_ids.tolist()
    assert [s.s for s in scenes] == w.frames[win, 0].tolist()
    assert [s.e for s in scenes] == w.frames[win, -1].tolist()
    assert {s.fps for s in scenes} == {2.5}
    again = D.windows(rows)
    assert np.array_equal(again.traj, w.traj)
    assert np.array_equal(again.frames, w.frames)
    assert np.array_equal(again.ped_ids, w.ped_ids)
    assert np.array_equal(again.seq_start_end, w.seq_start_end)


def test_trajnet_lines_are_scene_then_track_objects(tmp_path: Path) -> None:
    rows = np.array([[10 * f, 5, f * 0.5, 1.0] for f in range(20)], dtype=float)
    path = tmp_path / "one.ndjson"
    F.write_trajnet_ndjson(path, D.windows(rows), tag=[1, []])
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert lines[0] == {"scene": {"id": 0, "p": 5, "s": 0, "e": 190, "fps": 2.5, "tag": [1, []]}}
    assert lines[1] == {"track": {"f": 0, "p": 5, "x": 0.0, "y": 1.0}}
    assert lines[20] == {"track": {"f": 190, "p": 5, "x": 9.5, "y": 1.0}}
    assert len(lines) == 21


def test_trajnet_writer_needs_a_source_for_multi_file_windows(tmp_path: Path) -> None:
    w = D.load_split("univ", "test")
    with pytest.raises(ValueError, match="pass source"):
        F.write_trajnet_ndjson(tmp_path / "x.ndjson", w)
    with pytest.raises(ValueError, match="source 2 out of range"):
        F.write_trajnet_ndjson(tmp_path / "x.ndjson", w, source=2)
