"""Body part shapes and each pair's part point (coboguider.kinematics.body_shapes)."""

import numpy as np
from scipy.spatial.transform import Rotation

from coboguider.config import BodyPart
from coboguider.kinematics.body_shapes import CapsulePairs, body_geometry, pair_centres

LENGTHS = (0.0, 0.22, 0.0, 0.3)
N_LINKS = 3


def test_spheres_only_have_no_capsule_pairs_and_keep_their_centres():
    assert CapsulePairs.of((0.0, 0.0), N_LINKS) is None
    centres = np.ones((2, 3))
    assert pair_centres(centres, None, None, np.zeros((6, 3))) is centres
    shape, radius, length = body_geometry(BodyPart("forearm", 0.05, shape="capsule", length_m=0.22))
    assert (type(shape).__name__, radius, length) == ("Capsule", 0.05, 0.22)


def test_a_capsule_pair_takes_the_segment_point_nearest_to_its_witness_in_one_instant_and_in_a_block():
    rng = np.random.default_rng(4)
    capsules = CapsulePairs.of(LENGTHS, N_LINKS)
    assert capsules is not None and list(capsules.pairs) == [3, 4, 5, 9, 10, 11]
    t, n = 20, len(LENGTHS)
    centres = rng.normal(size=(t, n, 3))
    rotations = Rotation.random(t * n, random_state=rng).as_matrix().reshape(t, n, 3, 3)
    witness = rng.normal(size=(t, n * N_LINKS, 3))
    block = pair_centres(centres, rotations, capsules, witness)
    for i in range(t):
        instant = pair_centres(centres[i], rotations[i], capsules, witness[i])
        np.testing.assert_array_equal(instant, block[i])
        for pair in range(n * N_LINKS):
            body = pair // N_LINKS
            axis, half = rotations[i, body, :, 2], LENGTHS[body] / 2
            samples = centres[i, body] + np.linspace(-half, half, 2001)[:, None] * axis  # brute force
            nearest = samples[np.linalg.norm(samples - witness[i, pair], axis=1).argmin()]
            np.testing.assert_allclose(instant[pair], nearest, atol=half / 1000 + 1e-12)
