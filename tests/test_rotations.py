import numpy as np

from shadowhand_env import rotations as R


def test_pybullet_round_trip_and_order():
    q = np.array([0.9, 0.1, -0.3, 0.3])
    assert np.allclose(R.to_pybullet(q), [0.1, -0.3, 0.3, 0.9])
    assert np.allclose(R.from_pybullet(R.to_pybullet(q)), q)


def test_multiply_and_angle():
    rng = np.random.default_rng(0)
    q = R.random_uniform(rng, 50)
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
    ident = np.broadcast_to([1.0, 0, 0, 0], q.shape)
    assert np.allclose(R.multiply(q, ident), q)
    assert np.allclose(R.angle_between(q, q), 0.0, atol=1e-6)
    z = R.from_axis_angle([0, 0, 1.0], 0.5)
    assert np.isclose(R.angle_between(z, [1.0, 0, 0, 0]), 0.5)
    assert np.isclose(R.angle_between(-z, [1.0, 0, 0, 0]), 0.5)  # q and -q are one rotation
    two = R.multiply(z, z)
    assert np.isclose(R.yaw(two), 1.0)


def test_matrix_round_trip_batched():
    rng = np.random.default_rng(1)
    q = R.random_uniform(rng, (4, 5))
    assert np.allclose(R.from_matrix(R.to_matrix(q)), R.canonical(q))
    v = rng.normal(size=(4, 5, 3))
    assert np.allclose(R.rotate(q, v), np.einsum("...ij,...j->...i", R.to_matrix(q), v))


def test_euler_is_intrinsic_xyz():
    e = [0.3, -0.2, 0.9]
    m = R.to_matrix(R.from_euler(e))
    rx = R.to_matrix(R.from_axis_angle([1, 0, 0.0], e[0]))
    ry = R.to_matrix(R.from_axis_angle([0, 1, 0.0], e[1]))
    rz = R.to_matrix(R.from_axis_angle([0, 0, 1.0], e[2]))
    assert np.allclose(m, rx @ ry @ rz)
