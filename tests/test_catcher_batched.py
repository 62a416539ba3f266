"""The planner's batched math gives each item bit for bit what the one-item form gives.

The drag catcher weighs its catch candidates all at once (``forward_many``,
``approach_poses_world``, ``candidates``): its decisions are the ones made candidate by candidate
only if batching changes no bit, which these check over many seeded samples and batch sizes.
"""

import numpy as np

from vision_controller.arm import IRB2000
from vision_controller.grasp import approach_pose_world, approach_poses_world
from vision_controller.interception import _meetings, meeting
from vision_controller.kinematics import forward, forward_many


def test_forward_many_is_forward_for_each_pose():
    rng = np.random.default_rng(31)
    for n in (1, 2, 7, 171, 500):
        q = rng.uniform(-3.0, 3.0, (n, 6))
        assert np.array_equal(forward_many(IRB2000, q), np.array([forward(IRB2000, row) for row in q]))
        assert np.array_equal(forward_many(IRB2000, q)[: n // 2], forward_many(IRB2000, q[: n // 2]))


def test_approach_poses_are_approach_pose_for_each_catch():
    rng = np.random.default_rng(32)
    for n in (1, 3, 171, 400):
        p, v = rng.uniform(-4.0, 0.0, (n, 3)), rng.normal(0.0, 5.0, (n, 3))
        f, r = rng.choice([1.0, 0.75, 0.5, 0.0], n), rng.choice([0.0, 0.4, -1.2], n)
        y = rng.choice([0.0, np.deg2rad(10.0), -np.deg2rad(10.0)], n)
        single = np.array([approach_pose_world(p[i], v[i], f[i], r[i], y[i]) for i in range(n)])
        assert np.array_equal(approach_poses_world(p, v, f, r, y), single)


def test_meetings_are_meeting_for_each_pose():
    rng = np.random.default_rng(33)
    n = 300
    p, v = rng.uniform(-4.0, 0.0, (n, 3)), rng.normal(0.0, 5.0, (n, 3))
    T = approach_poses_world(
        p + rng.normal(0.0, 0.05, (n, 3)), v + rng.normal(0.0, 2.0, (n, 3)), [0.5] * n, [0.0] * n, [0.0] * n
    )
    batched = np.column_stack(_meetings(T, p, v))
    assert np.array_equal(batched, np.array([meeting(T[i], p[i], v[i]) for i in range(n)]))
    assert np.any(np.isinf(batched[:, 0])) and np.any(np.isfinite(batched[:, 0]))  # both kinds of meeting
