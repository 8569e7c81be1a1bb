"""SPEC 4 data protocol: counts, windows, rounding, file boundaries, errors, frame tables."""
from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import numpy as np
import pytest

from learned.protocol import data as D

REPO_DATA = Path(__file__).resolve().parents[2] / "learned" / "protocol" / "assets"

# SPEC 4 table: (pedestrian-windows, windows) for min_peds = 1 and min_peds = 2.
SPEC4_COUNTS = {
    "eth": ((364, 253), (181, 70)),
    "hotel": ((1197, 445), (1053, 301)),
    "univ": ((24334, 947), (24334, 947)),
    "zara1": ((2356, 705), (2253, 602)),
    "zara2": ((5910, 998), (5833, 921)),
}


def _write(path: Path, rows) -> Path:
    path.write_text("".join("\t".join(str(v) for v in r) + "\n" for r in rows))
    return path


def _naive_windows(rows: np.ndarray, seq_len: int, min_peds: int):
    """Social GAN's loop, written out slowly: (start frame index, ped id, (seq_len, 2) track) triples."""
    frames = sorted(set(rows[:, 0].tolist()))
    out = []
    for idx in range(len(frames) - seq_len + 1):
        in_window = frames[idx : idx + seq_len]
        found = []
        for ped in sorted(set(rows[np.isin(rows[:, 0], in_window), 1].tolist())):
            track = []
            for f in in_window:
                hit = rows[(rows[:, 0] == f) & (rows[:, 1] == ped)]
                if len(hit) == 1:
                    track.append(np.round(hit[0, 2:4], 4))
            if len(track) == seq_len:
                found.append((idx, int(ped), np.array(track)))
        if len(found) >= min_peds:
            out.extend(found)
    return out


# ---------------------------------------------------------------------------------------- counts
@pytest.mark.parametrize("scene", list(SPEC4_COUNTS))
@pytest.mark.parametrize("min_peds", [1, 2])
def test_test_set_counts_match_spec(scene: str, min_peds: int) -> None:
    w = D.load_split(scene, "test", min_peds=min_peds)
    assert (w.num_peds, w.num_windows) == SPEC4_COUNTS[scene][min_peds - 1]


@pytest.mark.parametrize("name", ["crowds_zara01_val.txt", "biwi_hotel_val.txt"])
def test_loader_matches_naive_social_gan_loop_on_real_file(name: str) -> None:
    rows = D.read_sgan_txt(REPO_DATA / "eth_ucy/eth/val" / name)
    for min_peds in (1, 2):
        ref = _naive_windows(rows, 20, min_peds)
        w = D.windows(rows, min_peds=min_peds)
        assert w.num_peds == len(ref)
        assert np.array_equal(w.start_index[w.window_of], [r[0] for r in ref])
        assert np.array_equal(w.ped_ids, [r[1] for r in ref])
        assert np.array_equal(w.traj, np.stack([r[2] for r in ref]))


# --------------------------------------------------------------------------------------- windows
def test_sliding_by_one_frame_over_gapped_frame_ids() -> None:
    # One pedestrian over 23 unique frames whose ids have gaps: still 23 - 20 + 1 = 4 windows.
    frame_ids = [0, 10, 20, 70, 80, 90, 100, 110, 170, 180, 190, 200, 210, 220, 230, 240, 300, 310, 320,
                 330, 340, 350, 360]
    rows = np.array([[f, 1, 0.5 * i, -0.25 * i] for i, f in enumerate(frame_ids)])
    w = D.windows(rows)
    assert w.num_windows == 4 and w.num_peds == 4
    assert np.array_equal(w.frames, [frame_ids[s : s + 20] for s in range(4)])
    assert np.array_equal(w.start_index, [0, 1, 2, 3])
    for s in range(4):
        expected = np.array([[0.5 * i, -0.25 * i] for i in range(s, s + 20)])
        assert np.array_equal(w.traj[s], expected)
    assert np.array_equal(w.seq_start_end, [[0, 1], [1, 2], [2, 3], [3, 4]])


def test_pedestrian_missing_in_one_frame_is_left_out_of_windows_covering_it() -> None:
    rows = [[10 * f, 1, f, 0.0] for f in range(25)]
    rows += [[10 * f, 2, f, 1.0] for f in range(25) if f != 22]  # ped 2 absent at frame index 22
    w = D.windows(np.array(rows, dtype=float))
    # 6 windows (starts 0..5). Ped 2 is complete only in windows ending before index 22: starts 0, 1, 2.
    assert w.num_windows == 6
    assert np.array_equal(np.diff(w.seq_start_end, axis=1)[:, 0], [2, 2, 2, 1, 1, 1])
    assert np.array_equal(w.ped_ids, [1, 2, 1, 2, 1, 2, 1, 1, 1])


def test_min_peds_drops_windows_with_fewer_complete_pedestrians() -> None:
    rows = [[f, 1, f, 0.0] for f in range(21)] + [[f, 2, f, 1.0] for f in range(20)]
    data = np.array(rows, dtype=float)
    assert D.windows(data, min_peds=1).num_windows == 2  # starts 0 (both) and 1 (ped 1 only)
    w2 = D.windows(data, min_peds=2)
    assert w2.num_windows == 1 and np.array_equal(w2.ped_ids, [1, 2])
    assert D.windows(data, min_peds=3).num_windows == 0


def test_skip_keeps_every_skip_th_start() -> None:
    rows = np.array([[f, 1, f, 0.0] for f in range(30)], dtype=float)
    assert np.array_equal(D.windows(rows, skip=3).start_index, [0, 3, 6, 9])


def test_positions_are_rounded_to_four_decimals() -> None:
    rows = np.array([[f, 7, 1.23456789 + f, -2.00005001] for f in range(20)], dtype=float)
    w = D.windows(rows)
    assert w.traj[0, 0, 0] == 1.2346 and w.traj[0, 5, 0] == 6.2346 and w.traj[0, 0, 1] == -2.0001
    # And on a real file: zara1's first row is "0.0 1.0 13.4487205051 3.93788669527".
    table = D.load_split("zara1", "test").tables[0]
    ids, pos = table.at(0)
    assert ids[0] == 1 and pos[0].tolist() == [13.4487, 3.9379]


def test_obs_and_pred_split_the_window_8_12() -> None:
    w = D.load_split("eth", "test")
    assert D.OBS_LEN == 8 and D.PRED_LEN == 12 and D.DT == 0.4
    assert w.obs.shape == (364, 8, 2) and w.pred.shape == (364, 12, 2)
    assert np.array_equal(np.concatenate([w.obs, w.pred], axis=1), w.traj)


def test_windows_never_span_two_files(tmp_path: Path) -> None:
    # Ped 1 walks 12 frames in file a and the next 12 frames in file b: 24 frames in all but at most
    # 12 per file, so no 20-frame window may exist.
    folder = tmp_path / "toy" / "test"
    folder.mkdir(parents=True)
    _write(folder / "a.txt", [[10 * f, 1, f, 0.0] for f in range(12)])
    _write(folder / "b.txt", [[10 * f, 1, f, 0.0] for f in range(12, 24)])
    assert D.load_split("toy", "test", root=tmp_path).num_windows == 0
    rows = np.concatenate([D.read_sgan_txt(folder / "a.txt"), D.read_sgan_txt(folder / "b.txt")])
    assert D.windows(rows).num_windows == 5  # the same rows in one file would give 24 - 19 windows


def test_multi_file_split_packs_sources_in_name_order() -> None:
    w = D.load_split("univ", "test")
    assert [Path(f).name for f in w.files] == ["students001.txt", "students003.txt"]
    assert np.all(np.diff(w.source) >= 0) and set(w.source.tolist()) == {0, 1}
    sse = w.seq_start_end
    assert sse[0, 0] == 0 and sse[-1, 1] == w.num_peds and np.array_equal(sse[1:, 0], sse[:-1, 1])


def test_windows_arrays_are_typed_and_read_only() -> None:
    w = D.load_split("hotel", "test")
    assert w.traj.dtype == np.float64 and w.traj.shape == (1197, 20, 2)
    for arr in (w.seq_start_end, w.ped_ids, w.frames, w.start_index, w.source):
        assert arr.dtype == np.int64
    with pytest.raises(ValueError):
        w.traj[0, 0, 0] = 1.0


# ------------------------------------------------------------------------------------ frame table
def test_frame_positions_list_every_pedestrian_of_the_raw_frame() -> None:
    path = REPO_DATA / "eth_ucy/eth/test/biwi_eth.txt"
    rows = D.read_sgan_txt(path)
    w = D.load_split("eth", "test")
    some_incomplete = False
    for win in range(0, w.num_windows, 17):
        a, b = w.seq_start_end[win]
        for step in (0, 7, 19):
            frame = w.frames[win, step]
            ids, pos = w.frame_positions(int(w.source[win]), int(frame))
            raw = rows[rows[:, 0] == frame]
            raw = raw[np.argsort(raw[:, 1])]
            assert np.array_equal(ids, raw[:, 1].astype(int))
            assert np.array_equal(pos, np.round(raw[:, 2:4], 4))
            ids2, pos2 = w.present(win, step)
            assert np.array_equal(ids2, ids) and np.array_equal(pos2, pos)
            # The window's complete pedestrians are among them, at their window positions.
            where = np.searchsorted(ids, w.ped_ids[a:b])
            assert np.array_equal(ids[where], w.ped_ids[a:b])
            assert np.array_equal(pos[where], w.traj[a:b, step])
            some_incomplete |= len(ids) > b - a
    assert some_incomplete  # the table really holds more than the complete pedestrians


def test_present_before_the_window() -> None:
    rows = np.array([[10 * f, 1, f, 0.0] for f in range(21)] + [[0, 2, 5.0, 5.0]], dtype=float)
    w = D.windows(rows)
    ids, pos = w.present(0, -1)
    assert ids.shape == (0,) and pos.shape == (0, 2)  # window 0 starts at the file's first frame
    ids, pos = w.present(1, -1)  # window 1 starts at frame 10; frame 0 holds peds 1 and 2
    assert ids.tolist() == [1, 2] and pos.tolist() == [[0.0, 0.0], [5.0, 5.0]]


def test_frame_positions_errors() -> None:
    w = D.load_split("eth", "test")
    with pytest.raises(ValueError, match="frame 785 is not in this file"):
        w.frame_positions(0, 785)
    with pytest.raises(ValueError, match="file_index 3"):
        w.frame_positions(3, 780)
    with pytest.raises(ValueError, match="step 20"):
        w.present(0, 20)


# ------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "lines, message",
    [
        (["0\t1\t1.0\t2.0", "10\t1\t1.0"], r"bad\.txt: line 2: expected 4 columns"),
        (["0\t1\t1.0\t2.0", "", "10\t1\tabc\t2.0"], r"bad\.txt: line 3: not a number"),
        (["0\t1\tnan\t2.0"], r"bad\.txt: line 1: NaN or inf"),
        (["0\t1\t1.0\t2.0", "0\t2\t1.0\t2.0", "0.0\t1.0\t3.0\t4.0"], r"line 3: frame 0 ped 1 already given on line 1"),
    ],
)
def test_read_sgan_txt_names_file_and_line(tmp_path: Path, lines: list[str], message: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=message):
        D.read_sgan_txt(path)


def test_read_sgan_txt_accepts_spaces_and_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "ok.txt"
    path.write_text("780 1.0 8.46 3.59\n\n790  1.0\t9.57 3.79\n")
    assert D.read_sgan_txt(path).tolist() == [[780.0, 1.0, 8.46, 3.59], [790.0, 1.0, 9.57, 3.79]]


def test_windows_rejects_bad_arrays() -> None:
    good = np.array([[f, 1, f, 0.0] for f in range(20)], dtype=float)
    with pytest.raises(ValueError, match="shape"):
        D.windows(good[:, :3])
    bad = good.copy()
    bad[4, 1] = 1.5
    with pytest.raises(ValueError, match="row 4: ped id 1.5 is not an integer"):
        D.windows(bad)
    bad = good.copy()
    bad[6, 3] = np.inf
    with pytest.raises(ValueError, match="row 6 has NaN or inf"):
        D.windows(bad)
    with pytest.raises(ValueError, match="rows 2 and 20 both give frame 2 ped 1"):
        D.windows(np.vstack([good, good[2]]))
    with pytest.raises(ValueError, match="min_peds"):
        D.windows(good, min_peds=0)


def test_load_split_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="split must be one of"):
        D.load_split("eth", "testing")
    with pytest.raises(ValueError, match="no folder"):
        D.load_split("nowhere", "test")
    (tmp_path / "empty" / "test").mkdir(parents=True)
    with pytest.raises(ValueError, match="no .txt files"):
        D.load_split("empty", "test", root=tmp_path)


# ------------------------------------------------------------------------------------ data files
def test_shipped_files_match_the_manifest() -> None:
    with (REPO_DATA / "MANIFEST.tsv").open() as fh:
        entries = list(csv.DictReader(fh, delimiter="\t"))
    assert len(entries) == 74
    on_disk = sorted(str(p.relative_to(REPO_DATA)) for p in (REPO_DATA / "eth_ucy").rglob("*.txt"))
    assert on_disk == sorted(e["file"] for e in entries)
    for e in entries:
        blob = (REPO_DATA / e["file"]).read_bytes()
        assert len(blob) == int(e["bytes"])
        assert hashlib.sha1(b"blob %d\0" % len(blob) + blob).hexdigest() == e["git_blob_sha1"], e["file"]


def test_data_root_order_and_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(D.DATA_ENV, raising=False)
    assert D.data_root() == D.PACKAGE_DATA and (D.PACKAGE_DATA / "zara1" / "test").is_dir()
    copy = tmp_path / "mine"
    (copy / "zara1" / "test").mkdir(parents=True)
    (copy / "zara1" / "test" / "a.txt").write_text("1\t1\t0.0\t0.0\n")
    monkeypatch.setenv(D.DATA_ENV, str(copy))
    assert D.data_root() == copy and D.split_files("zara1", "test") == [copy / "zara1" / "test" / "a.txt"]
    assert D.data_root(REPO_DATA / "eth_ucy") == REPO_DATA / "eth_ucy"  # the argument comes first
    monkeypatch.setenv(D.DATA_ENV, str(tmp_path / "missing"))
    with pytest.raises(ValueError, match=r"no ETH/UCY data folder .*missing \(given by \$SOFGAN_DATA\)"):
        D.data_root()  # never a silent fallback to the shipped copy
    with pytest.raises(ValueError, match="given by the argument"):
        D.data_root(tmp_path / "nope")
