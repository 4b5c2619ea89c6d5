import csv

import numpy as np

from shadowhand_env import joints as J
from shadowhand_env.kinematics import BODIES
from shadowhand_env.physics import pb
from shadowhand_env.rotations import from_axis_angle, from_euler
from shadowhand_env.urdf import URDF_PATH, generate_urdf


def test_committed_urdf_is_regenerated_byte_for_byte():
    assert URDF_PATH.read_bytes() == generate_urdf().encode()


def test_urdf_joints_match_the_joint_table():
    client = pb.connect(pb.DIRECT)
    try:
        hand = pb.loadURDF(str(URDF_PATH), useFixedBase=True, physicsClientId=client)
        info = [pb.getJointInfo(hand, j, physicsClientId=client) for j in range(pb.getNumJoints(hand, client))]
        by_name = {i[1].decode(): i for i in info}
        assert sorted(by_name) == sorted(J.JOINT_NAMES)
        for name, (lo, hi) in J.JOINT_LIMITS.items():
            assert np.isclose(by_name[name][8], lo) and np.isclose(by_name[name][9], hi), name
    finally:
        pb.disconnect(client)


def _parse_rot(text):
    if not text:
        return np.array([1.0, 0, 0, 0])
    kind, *vals = text.split()
    vals = [float(v) for v in vals]
    if kind == "euler":
        return from_euler(vals)
    if kind == "axisangle":
        return from_axis_angle(vals[:3], vals[3])
    return np.array(vals)


def test_table_agrees_with_the_shared_reference(shared_dir):
    rows = {r["body"]: r for r in csv.DictReader(open(shared_dir / "reference" / "shadow_hand_kinematics.csv"))}
    for b in BODIES:
        if b.name == "forearm":
            continue  # our own fixed base replaces the mount and the convex forearm mesh
        r = rows[b.name]
        assert r["parent"] == b.parent, b.name
        assert np.allclose([float(v) for v in r["pos"].split()], b.pos), b.name
        assert np.allclose(_parse_rot(r["rot"]), b.quat, atol=1e-6), b.name
        assert r["joint"] == b.joint
        assert np.allclose([float(v) for v in r["axis"].split()], b.axis), b.name
        assert np.allclose([float(v) for v in r["range"].split()], b.range), b.name
        assert np.isclose(float(r["mass"]), b.mass), b.name
        shapes = [s for s in r["collision"].split(";") if s.strip()]
        assert len(shapes) == len(b.shapes), b.name
        for text, shape in zip(shapes, b.shapes, strict=True):
            kind, size = text.split()[0], text.split("size=")[1].split(" pos=")[0].split()
            assert kind == shape.kind and np.allclose([float(v) for v in size], shape.size), b.name


def test_action_mapping_round_trip_and_coupling():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (10, J.N_ACTUATORS))
    assert np.allclose(J.targets_to_action(J.action_to_targets(a)), a)
    q = J.actuators_to_joints(J.action_to_targets(a))
    for follower, leader in J.COUPLED.items():
        assert np.array_equal(q[:, J.JOINT_INDEX[follower]], q[:, J.JOINT_INDEX[leader]])
    assert np.allclose(J.action_to_targets(np.full(20, 5.0)), J.ACTUATOR_HIGH)  # clipped
