import numpy as np
import pytest

from bus import convert


def test_image_round_trip_and_bad_data():
    img = np.random.default_rng(1).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    msg = convert.image_to_msg(img, 5, "left")
    np.testing.assert_array_equal(convert.msg_to_image(msg), img)
    ids = np.arange(48, dtype=np.int32).reshape(6, 8) - 1
    np.testing.assert_array_equal(convert.msg_to_image(convert.image_to_msg(ids, 5, "l", "32SC1")), ids)
    msg.data = msg.data[:-1]
    with pytest.raises(ValueError, match="inconsistent"):
        convert.msg_to_image(msg)


def test_pose_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(20):
        A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        A *= np.sign(np.linalg.det(A))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = A, rng.normal(size=3)
        np.testing.assert_allclose(convert.msg_to_pose(convert.pose_to_msg(T)), T, atol=1e-9)


def test_trajectory_and_cloud_round_trip():
    t = np.linspace(0, 1, 5)
    q = np.outer(t, np.arange(6))
    t2, q2, qd2, qdd2 = convert.trajectory_arrays(convert.trajectory_msg(t, q, q * 0 + 1, q * 0))
    np.testing.assert_allclose(q2, q) and np.testing.assert_allclose(qd2, 1)
    pts = np.random.default_rng(3).normal(size=(10, 3))
    msg = convert.cloud_to_msg(pts, np.arange(10) - 1, np.full(10, 0.5), np.arange(10) % 2 == 0, np.ones(3), 9)
    back = convert.msg_to_cloud(msg)
    np.testing.assert_allclose(back["points"], pts, atol=1e-6)
    assert back["class_ids"].tolist() == list(range(-1, 9)) and back["free_only"].sum() == 5
    np.testing.assert_allclose(back["origin"], 1)
