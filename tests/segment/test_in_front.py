"""Which occluder pixels stand in front of the object, by hand."""

import numpy as np

from nerfaug.segment.object_masks import in_front


def test_an_occluder_behind_the_object_is_not_in_front():
    occ = np.array([[[1, 1, 1, 1, 0]]], bool)
    occ_depth = np.array([[[0.10, 0.30, 0.0, 0.10, 0.1]]])
    alpha = np.array([[[1.0, 1.0, 1.0, 0.2, 1.0]]])
    depth = np.array([[[0.20, 0.20, 0.20, 0.20, 0.2]]])
    # nearer | behind (a pad behind the held object) | depth unknown | outside the silhouette | no occluder
    assert in_front(occ, occ_depth, alpha, depth).tolist() == [[[True, False, True, True, False]]]


def test_a_pad_pressing_on_the_object_is_not_in_front():
    occ = np.ones((1, 1, 3), bool)
    alpha = np.ones((1, 1, 3))
    depth = np.full((1, 1, 3), 0.20)
    occ_depth = np.array([[[0.197, 0.194, 0.19]]])  # 3, 6 and 10 mm nearer than the object's render
    assert in_front(occ, occ_depth, alpha, depth).tolist() == [[[False, True, True]]]
    assert in_front(occ, occ_depth, alpha, depth, margin_m=0.0).tolist() == [[[True, True, True]]]
