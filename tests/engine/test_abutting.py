"""Obstacles whose pieces abut push twice at each joint; a crowd step says so once (SPEC 2.7: a crowd's
obstacles are merged where pieces abut), and the merged obstacles push as one wall."""
import warnings

import numpy as np
import pytest
from shapely.geometry import box

import sfm

PIECES = [box(0.0, 0.0, 2.0, 0.5), box(2.0, 0.0, 4.0, 0.5)]  # one wall of two abutting boxes
STATE = sfm.State.create([[2.0, 0.9]], [[2.0, 5.0]])  # right above the joint


def test_a_crowd_step_warns_once_about_abutting_pieces():
    obstacles = sfm.Obstacles.from_geometries(PIECES)
    assert obstacles.abutting_pieces == 1
    with pytest.warns(UserWarning, match="merge=True"):
        sfm.step(STATE, obstacles=obstacles, params=sfm.Params.crowd())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sfm.step(STATE, obstacles=obstacles, params=sfm.Params.crowd())  # once per Obstacles


def test_merged_pieces_and_the_papers_parameters_do_not_warn():
    merged = sfm.Obstacles.from_geometries(PIECES, merge=True)
    apart = sfm.Obstacles.from_geometries([box(0.0, 0.0, 1.0, 0.5), box(2.0, 0.0, 3.0, 0.5)])
    assert merged.abutting_pieces == 0 and apart.abutting_pieces == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sfm.step(STATE, obstacles=merged, params=sfm.Params.crowd())
        sfm.step(STATE, obstacles=apart, params=sfm.Params.crowd())
        sfm.step(STATE, obstacles=sfm.Obstacles.from_geometries(PIECES))  # the paper's: features unchanged


def test_the_joint_pushes_twice_unmerged_and_once_merged():
    # The reason for the warning, measured: above the joint the two pieces' forces add up.
    pos, vel, goal = np.array([[2.0, 0.9]]), np.zeros((1, 2)), np.array([[2.0, 0.9]])
    split = sfm.compute_forces(pos, vel, goal, obstacles=sfm.Obstacles.from_geometries(PIECES)).obstacle
    one = sfm.compute_forces(pos, vel, goal, obstacles=sfm.Obstacles.from_geometries(PIECES, merge=True)).obstacle
    # Twice the top edge's push; the merged box also feels its far bottom edge (e^-5 of it: 0.7 %).
    assert split[0, 0] == 0.0 and one[0, 0] == 0.0
    assert 1.98 < split[0, 1] / one[0, 1] < 2.0
