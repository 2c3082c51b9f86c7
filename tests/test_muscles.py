"""experiment §3: the pair layout reproduces K_BAM and the damping law."""

import numpy as np

from muscoord.bodies import compile_model
from muscoord.config import load_group
from muscoord.muscles import damping, incidence_matrix, joint_matrix
from tests.conftest import spec_stiffness_matrix


def test_monoped_and_biped_pair_matrices():
    rng = np.random.default_rng(0)
    for task in ("monoped", "biped"):
        body = compile_model(load_group("task", task))
        a = incidence_matrix(body.pairs, body.n_joints)
        k = rng.uniform(0, 1500, body.n_pairs)
        nj = body.n_joints
        np.testing.assert_allclose(joint_matrix(k, a), spec_stiffness_matrix(task, k[:nj], k[nj:]))


def test_damping_follows_stiffness():
    np.testing.assert_allclose(damping([0.0, 1500.0, 50.0], 0.02), [0.0, np.sqrt(30.0), 1.0])


def test_damping_in_place_equals_damping():
    k = np.array([[0.0, 1500.0, 50.0, 333.3]])
    out = np.empty_like(k)
    assert damping(k, 0.02, out=out) is out
    np.testing.assert_array_equal(out, damping(k, 0.02))
