"""Fitting the rollout (`learned.model.rollout_fit`): a fit recovers dynamics that made the paths, and the
parameter plumbing is exact."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import sfm
from learned.model import rollout_fit as F
from learned.model.rollout import RolloutParams, roll_out, window_surroundings
from learned.protocol.data import load_split, select_windows


@pytest.fixture(scope="module")
def windows():
    w = load_split("zara1", "val")
    return select_windows(w, np.arange(0, w.num_windows, 8))  # every 8th window: crowded and empty ones


def test_a_fit_recovers_the_dynamics_that_made_the_paths(windows):
    # Futures made by a known rollout toward the true end points (which it does not quite reach: people are
    # in the way); a fit toward the same goals, started elsewhere, finds the dynamics again.
    truth = RolloutParams(k_p=1.2, person=sfm.Interaction(A=2.0, B=0.4, d=0.0))  # bodies: %c = 0 at the truth
    obs = windows.obs
    made = roll_out(obs[:, -1], obs[:, -1] - obs[:, -2], windows.pred[None, :, -1], windows.window_of, truth,
                    window_surroundings(windows))[0]
    traj = np.concatenate([obs, made], axis=1)
    traj.flags.writeable = False
    synthetic = replace(windows, traj=traj)
    data = F.FitData.of(synthetic, goals=windows.pred[:, -1])
    start = replace(truth, k_p=2.4, person=replace(truth.person, A=1.0))
    assert data.score(start)["ade"] > 0.005
    fitted = F.fit(data, start, names=("k_p", "person.A"), factors=(0.5, 2.0), rounds=2, progress=False)
    assert fitted.k_p == pytest.approx(1.2) and fitted.person.A == pytest.approx(2.0)
    assert fitted.fit["fitted"]["ade"] < 1e-9
    assert fitted.robot.A == pytest.approx(2.66 * truth.k_v / 2.3)  # Ferrer's, scaled by the tracking
    assert set(fitted.fit["sensitivity"]) == {"k_p", "person.A", "radius"}  # and the fixed radius


def test_get_and_set_reach_nested_fields():
    p = RolloutParams()
    q = F.set_(F.set_(p, "person.B", 0.3), "k_v", 2.0)
    assert F.get(q, "person.B") == 0.3 and F.get(q, "k_v") == 2.0 and q.person.A == p.person.A
    assert p.person.B != 0.3  # frozen: the original is unchanged


def test_the_cut_off_choice_keeps_what_matters_and_else_the_shortest(windows):
    # Futures made with strong person forces felt from 6 m: cutting them at 1 m costs more than the 1 mm tie, so
    # 6 m is kept; without person forces every cut-off scores the same and the shortest wins.
    truth = RolloutParams(k_v=1.0, k_p=0.3, person=sfm.Interaction(A=4.0, B=1.5, d=0.0), person_cutoff=6.0)
    obs = windows.obs
    made = roll_out(obs[:, -1], obs[:, -1] - obs[:, -2], windows.pred[None, :, -1], windows.window_of, truth,
                    window_surroundings(windows))[0]
    synthetic = replace(windows, traj=np.concatenate([obs, made], axis=1))
    data = F.FitData.of(synthetic, goals=windows.pred[:, -1])
    chosen, scores = F.choose_cutoff(data, truth, choices=(6.0, 1.0))
    assert [s["person_cutoff"] for s in scores] == [6.0, 1.0]
    assert scores[0]["ade"] < 1e-9 and scores[1]["objective"] > scores[0]["objective"] + F.CONTACT_TIE
    assert chosen.person_cutoff == 6.0
    alone = replace(truth, people=False)
    chosen, scores = F.choose_cutoff(data, alone, choices=(6.0, 1.0))
    assert scores[0]["objective"] == scores[1]["objective"] and chosen.person_cutoff == 1.0
