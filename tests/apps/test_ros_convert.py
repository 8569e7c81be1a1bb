"""The ROS node's output stamps, without ROS: a prediction is stamped with its frame's stamp to the nanosecond
(a float cannot hold a ROS stamp of 1.7e9 s), a grid time between frames with integer nanoseconds."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from learned.apps.ros.convert import GridStamps, plan_positions, stamp_seconds
from learned.protocol.data import DT

T0_NS = 1_700_000_000_123_456_789  # an arbitrary nanosecond, far from any float grid


def _stamp(ns: int) -> SimpleNamespace:
    secs, nsecs = divmod(ns, 1_000_000_000)
    return SimpleNamespace(secs=secs, nsecs=nsecs)


def _taus(t0: float, n: int) -> np.ndarray:
    return t0 + DT * np.arange(n)  # the grid times as `learned.runtime.online` computes them


def test_a_frame_on_the_grid_gives_its_own_stamp_to_the_nanosecond() -> None:
    jitter = np.random.default_rng(1).integers(-400, 401, 50)  # ns, within the predictor's 1 µs
    frames = [T0_NS + 400_000_000 * i + int(j) for i, j in enumerate(jitter)]
    frames[0] = T0_NS
    clock = GridStamps()
    for ns in frames:
        clock.add(stamp_seconds(_stamp(ns)), _stamp(ns))
    got = [clock.of(float(tau)) for tau in _taus(stamp_seconds(_stamp(T0_NS)), 50)]
    assert got == [divmod(ns, 1_000_000_000) for ns in frames]
    # The float round trip would not do: rospy.Time.from_sec of the float misses most of them.
    floats = [round(stamp_seconds(_stamp(ns)) * 1e9) for ns in frames]
    assert sum(f != ns for f, ns in zip(floats, frames)) > 10


def test_a_grid_time_between_frames_is_the_first_stamp_plus_whole_steps() -> None:
    rng = np.random.default_rng(2)
    frames = [T0_NS] + [T0_NS + 100_000_000 * i + int(rng.integers(5_000_000, 30_000_000)) for i in range(1, 80)]
    clock = GridStamps()
    for ns in frames:  # a 10 Hz tracker off the grid: no frame lands on a grid time but the first
        clock.add(stamp_seconds(_stamp(ns)), _stamp(ns))
    got = [clock.of(float(tau)) for tau in _taus(stamp_seconds(_stamp(T0_NS)), 19)]
    assert got == [divmod(T0_NS + 400_000_000 * n, 1_000_000_000) for n in range(19)]


def test_no_grid_time_before_the_first_frame() -> None:
    with pytest.raises(ValueError, match="first frame"):
        GridStamps().of(1.0)


def test_the_ros_install_steps_agree_everywhere() -> None:
    """``sofgan ros --help``, docs/ros.md and ``.ci/run`` name the same Debian packages."""
    import os
    import re
    import subprocess
    import sys
    from pathlib import Path

    from learned.apps.ros import DEBIAN_PACKAGES

    root = Path(__file__).resolve().parents[2]
    doc = (root / "docs" / "ros.md").read_text(encoding="utf-8")
    doc_line = re.search(r"apt-get install -y --no-install-recommends (.*?)\n/usr/bin", doc.replace("\\\n", ""), re.S)
    ci = re.search(r'ROS_PACKAGES="(.*?)"', (root / ".ci" / "run").read_text(encoding="utf-8"), re.S)
    help_text = subprocess.run([sys.executable, "-m", "learned.cli", "ros", "--help"], capture_output=True, text=True,
                               check=True, cwd=root, env={**os.environ, "COLUMNS": "2000"}).stdout  # no wrapping
    help_line = re.search(r"--no-install-recommends (.*?); then", help_text)
    for where, found in (("docs/ros.md", doc_line), (".ci/run", ci), ("sofgan ros --help", help_line)):
        assert found is not None, f"{where}: no apt-get line"
        assert sorted(found.group(1).split()) == sorted(DEBIAN_PACKAGES), where


def _path(points, stamps_s=None) -> SimpleNamespace:
    stamps = [0.0] * len(points) if stamps_s is None else stamps_s
    return SimpleNamespace(poses=[
        SimpleNamespace(header=SimpleNamespace(stamp=_stamp(round(s * 1e9))),
                        pose=SimpleNamespace(position=SimpleNamespace(x=x, y=y)))
        for (x, y), s in zip(points, stamps)])


def test_a_robot_plan_is_read_at_the_grid_steps() -> None:
    # Unstamped: 0.4 s apart from the first step on; a short plan holds its last pose.
    got = plan_positions(_path([(1.0, 0.0), (2.0, 0.0), (3.0, 1.0)]), 100.0, 5)
    np.testing.assert_array_equal(got, [[1, 0], [2, 0], [3, 1], [3, 1], [3, 1]])
    # Stamped: a robot at 1 m/s along x from t = 100 s, sampled every 0.8 s: read at now + 0.4 n.
    stamps = [100.0 + 0.8 * i for i in range(8)]
    got = plan_positions(_path([(0.8 * i, 0.0) for i in range(8)], stamps), 100.2, 4)
    np.testing.assert_allclose(got[:, 0], 0.2 + 0.4 * np.arange(1, 5), atol=1e-6)
    assert plan_positions(_path([]), 0.0, 12) is None
    with pytest.raises(ValueError, match="increasing"):
        plan_positions(_path([(0, 0), (1, 0)], [5.0, 4.0]), 0.0, 3)
