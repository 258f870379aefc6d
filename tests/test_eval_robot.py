"""``humanx eval --robot h1``: the Unitree H1's physical and interaction metrics (eval/robot.py).

Real MuJoCo model (Unitree's MJCF: ../shared/models/unitree_h1, $HUMANX_H1_DIR or the
meshless copy envs/unitree_h1), real JAX forward kinematics and real batched IK (envs/retarget.py) on the first
clips of a small built-in test split. The physics row (an H1 policy on MJX) is not run here: its
batched rollout compiles for about a minute on the 2-core CPU; the rollout itself is
``humanx_jax.robot.simulator``, which tests/test_robot_react.py runs through ``simulate``.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from envs import h1

try:
    h1.model_dir()
except FileNotFoundError as e:  # pragma: no cover - the shared folder is there in CI
    pytest.skip(f"no H1 model: {e}", allow_module_level=True)

from envs import retarget as RT  # noqa: E402
from eval import metrics as M  # noqa: E402
from eval import robot as ER  # noqa: E402
from humanx_jax import skeleton as S  # noqa: E402
from humanx_jax.cli import main  # noqa: E402

N, T, IV_EVERY = 4, 40, 10     # the shapes of the rows test below: one compile of the metrics


def _standing(lift: float = 0.0) -> np.ndarray:
    """N clips of the H1 standing at the origin facing +X (soles on the floor), raised by
    ``lift`` m. -> (N, T, 26)."""
    q = h1.default_qpos(RT.default_model()).astype(np.float32)
    q[2] += lift
    return np.broadcast_to(q, (N, T, 26)).copy()


def _person(xy) -> np.ndarray:
    """A person standing at ``xy`` facing -X (towards the origin). -> (N, T, 22, 3)."""
    p = S.standing_pose(root_xy=xy, yaw=np.pi).astype(np.float32)
    return np.broadcast_to(p, (N, T, 22, 3)).copy()


def test_robot_body_from_the_mjcf():
    """The volume proxy: Unitree's collision geoms as capsules (the torso box as two), the six
    foot capsules marked; the measuring points at their links (the head at the helmet, the toe
    points ahead of the ankles)."""
    body = ER.default_body()
    assert len(body.radii) == 33 and int(body.foot.sum()) == 6
    assert body.capsule_ends.shape == (33, 2, 3) and np.all(body.radii > 0.01)
    assert body.point_offset.shape == (10, 3) and body.foot_points.tolist() == [1, 3, 2, 4]
    model, kin = RT.default_model(), RT.default_kinematics()
    torso = list(kin.body_ids).index(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY,
                                                       "torso_link"))
    assert body.point_body[5] == torso and body.point_offset[5, 2] > 0.6       # the helmet
    assert body.point_body[3] == kin.key_body[RT.KEYPOINT_NAMES.index("L_ankle")]
    assert body.point_offset[3, 0] > 0.1                                       # toes ahead


def test_robot_volume_feet_and_limits():
    """IV of the robot with a person standing where it stands is clearly > 0, of one 5 m away
    exactly 0; the standing robot neither penetrates, floats nor skates, a robot 10 cm up
    floats 95 mm (10 cm - the 5 mm tolerance); no joint-limit violations."""
    q = _standing()
    kp = np.asarray(RT.keypoints_from_qpos(RT.default_kinematics(), q))
    inside, far = _person((0.05, 0.0)), _person((5.0, 0.0))
    one = np.ones(N, np.float32)
    m_in, f_in = ER.robot_metrics(q, kp, inside, one, IV_EVERY)
    m_far, f_far = ER.robot_metrics(q, kp, far, one, IV_EVERY, reference=f_in)
    assert m_in["iv_cm3"] > 1000.0, m_in          # two bodies in one place
    assert m_far["iv_cm3"] == 0.0
    assert m_in["penetration_mm"] < 0.01 and m_in["floating_mm"] == 0.0
    assert m_in["skating_mm"] == 0.0 and m_in["keypoint_error_mm"] < 1e-3
    assert m_in["limit_violations"] == 0.0 and m_in["fid_cd"] < 1e-6
    assert m_far["fid_cd"] > 1.0 and np.all(np.asarray(f_far) > np.asarray(f_in))
    # the actor scaled with the scene: a smaller person overlaps less
    small, _ = ER.robot_metrics(q, kp, inside, 0.8 * one, IV_EVERY)
    assert 0.0 < small["iv_cm3"] < m_in["iv_cm3"]
    up, _ = ER.robot_metrics(_standing(0.1), kp, far, one, IV_EVERY)
    assert up["floating_mm"] == pytest.approx(95.0, abs=0.1) and up["penetration_mm"] == 0.0
    assert up["keypoint_error_mm"] == pytest.approx(100.0, abs=0.1)


def test_robot_rows_of_retargeted_reactions():
    """The rows of ``humanx eval --robot h1`` on real retargeted clips: the ground truth and a
    set of "plans" (the ground truth moved 30 cm, two seeds), every metric finite, no limit
    violations, FID_cd of the reference against itself 0, the reaction metrics left out; the
    cross-distances are those of the scene scaled to the robot."""
    from eval.sweep import load_test_split, robot_rows

    test = load_test_split(120, 0, T, N)
    moved = test["reactor"] + np.array([0.3, 0.0, 0.0], np.float32)
    rows = robot_rows([test["reactor"], moved], test, iv_every=IV_EVERY,
                      window_latency={"mean": 50.0, "ci95": 0.0}, progress=False)
    assert list(rows) == [ER.GT_ROW, ER.ROW]
    gt, row = rows[ER.GT_ROW], rows[ER.ROW]
    body_keys = {"penetration_mm", "floating_mm", "skating_mm", "iv_cm3", "fid_cd", "div_cd",
                 "keypoint_error_mm", "limit_violations"}
    assert set(gt) == body_keys
    assert set(row) == body_keys | {"robot_ms_per_frame_batch4", "robot_ms_per_frame_batch1",
                                    "window_latency_ms_batch1"}
    for key, v in row.items():
        assert np.isfinite(v["mean"]) and v["ci95"] >= 0, key
    assert not {"fid", "r_precision_top3", "mm_dist", "diversity"} & set(row)
    assert gt["fid_cd"]["mean"] == 0.0 and row["fid_cd"]["mean"] > 0.0   # seed 1 is moved
    assert gt["limit_violations"]["mean"] == 0.0 and row["limit_violations"]["mean"] == 0.0
    assert 1.0 < gt["keypoint_error_mm"]["mean"] < 40.0
    assert gt["penetration_mm"]["mean"] < 5.0 and gt["floating_mm"]["mean"] < 20.0
    assert 0.0 < row["robot_ms_per_frame_batch1"]["mean"] < 1000.0
    # the scaled scene: the robot's pelvis-to-pelvis cross-distance is the person's times the
    # scene factor (within the pelvis height the retargeting changes)
    from humanx_jax import robot as RB

    rt = RB.retarget_reactions(list(test["reactor"]), list(test["actor"]))
    _, feats = ER.robot_metrics(rt["qpos"], rt["targets"], rt["actor"], rt["scene_factor"],
                                IV_EVERY)
    human = M.cross_distance_features(test["reactor"], test["actor"])
    np.testing.assert_allclose(np.asarray(feats)[:, 0],
                               rt["scene_factor"] * np.asarray(human)[:, 0], atol=0.05)
    assert np.all(rt["scene_factor"] > 0.8) and np.all(rt["scene_factor"] < 1.2)


def test_cli_robot_errors(capsys):
    """Bad robot arguments fail before any work, as one line."""
    assert main(["eval", "--robot-tracker", "somewhere"]) == 2
    assert "use it with --robot h1" in capsys.readouterr().err
    assert main(["eval", "--robot", "h1", "--robot-tracker", "/nonexistent/h1"]) == 2
    assert "no H1 tracker checkpoint" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["eval", "--robot", "g1"])
