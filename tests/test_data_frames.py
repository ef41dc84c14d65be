"""Transforms, resampling, gap handling and the synthetic hand, on small hand-made inputs."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from data_pipeline import frames
from data_pipeline.dexycb import SequenceError
from data_pipeline.hand_motion import clip_ranges, hand_runs
from data_pipeline.synthetic_motion import FINGERS, episode


def test_quaternion_round_trip_and_convention():
    R = Rotation.random(20, random_state=0).as_matrix()
    q = frames.matrix_to_quat(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(frames.quat_to_matrix(q), R, atol=1e-12)
    # 90 deg about z in (w, x, y, z)
    np.testing.assert_allclose(frames.matrix_to_quat(Rotation.from_euler("z", 90, degrees=True)
                                                     .as_matrix()), [np.sqrt(.5), 0, 0, np.sqrt(.5)])
    xyzw = np.array([0.1, 0.2, 0.3, 0.9])
    assert frames.xyzw_to_wxyz(xyzw).tolist() == [0.9, 0.1, 0.2, 0.3]


def test_mirror_quats_is_conjugation_by_reflection():
    R = Rotation.random(10, random_state=1).as_matrix()
    q = frames.mirror_quats(frames.matrix_to_quat(R))
    np.testing.assert_allclose(frames.quat_to_matrix(q), frames.MIRROR_Y @ R @ frames.MIRROR_Y,
                               atol=1e-12)
    assert frames.mirror_positions(np.array([1.0, 2.0, 3.0])).tolist() == [1.0, -2.0, 3.0]


def test_resample_times_cover_the_clip():
    u = frames.resample_times(31, 30.0, 20.0)       # 1 s at 30 fps -> 21 samples at 20 Hz
    assert len(u) == 21 and u[0] == 0 and u[-1] == pytest.approx(30.0)
    assert len(frames.resample_times(30, 30.0, 30.0)) == 30


def test_resample_linear_and_slerp():
    x = np.arange(4.0)[:, None] * np.array([1.0, 2.0, 0.0])
    out = frames.resample_linear(x, np.array([0.0, 0.5, 2.25, 3.0]))
    np.testing.assert_allclose(out[:, 0], [0.0, 0.5, 2.25, 3.0])
    q = frames.matrix_to_quat(Rotation.from_euler("z", [[0], [90]], degrees=True).as_matrix())
    mid = frames.resample_slerp(q[:, None], np.array([0.5]))[0, 0]
    angle = Rotation.from_quat(frames.wxyz_to_xyzw(mid)).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(angle, [0, 0, 45], atol=1e-9)


def test_interpolate_gaps_fills_linearly():
    x = np.arange(6.0)[:, None] ** 1 * np.ones((6, 3))
    present = np.array([1, 0, 0, 1, 1, 1], bool)
    x[~present] = np.nan
    np.testing.assert_allclose(frames.interpolate_gaps(x, present)[:, 0], np.arange(6.0))


def test_clip_ranges_trim_fill_split_skip():
    p = np.array([0, 0, 1, 1, 0, 1, 1, 0, 0, 0, 1, 1, 0], bool)
    assert hand_runs(p) == [(2, 4), (5, 7), (10, 12)]
    assert clip_ranges(p, max_gap=1, long_gap="split", where="s") == [(2, 7), (10, 12)]
    assert clip_ranges(p, max_gap=3, long_gap="split", where="s") == [(2, 12)]
    with pytest.raises(SequenceError, match="hand missing for 3 frames") as e:
        clip_ranges(p, max_gap=1, long_gap="skip", where="s")
    assert e.value.reason == "long hand gap"
    with pytest.raises(SequenceError, match="no frame has a hand"):
        clip_ranges(np.zeros(5, bool), 1, "split", "s")


def test_synthetic_hand_has_bone_lengths_and_grasps_the_object():
    ep = episode(np.random.default_rng(0), [1, 4, 14], max_distractors=2, fps=30.0, noise_m=0.0)
    j = ep.joints
    assert j.shape[1:] == (21, 3) and (ep.object_pos.shape[1] == len(ep.object_ids))
    # each finger's three bones keep their (scaled) lengths in every frame: one hand scale
    ratios = []
    for fi, (_, _, bones) in enumerate(FINGERS.values()):
        ratios.append(np.linalg.norm(np.diff(j[:, 1 + 4 * fi:5 + 4 * fi], axis=1), axis=-1)
                      / np.array(bones))
    ratios = np.stack(ratios)
    assert np.ptp(ratios) < 1e-6 and 0.85 <= ratios.min() <= 1.15
    g = ep.grasp_index
    lift = ep.object_pos[-1, g, 2] - ep.object_pos[0, g, 2]
    assert 0.19 < lift < 0.31                      # lifted 20-30 cm
    others = [k for k in range(len(ep.object_ids)) if k != g]
    assert all(np.ptp(ep.object_pos[:, k], axis=0).max() == 0 for k in others)
    # while lifted the fingertips move rigidly with the object (distance to it constant)
    tips = j[:, [4, 8, 12, 16, 20]]
    d = np.linalg.norm(tips - ep.object_pos[:, g][:, None], axis=-1)
    np.testing.assert_allclose(d[-1], d[-5], atol=1e-9)
    start = np.linalg.norm(j[0, 0] - ep.object_pos[0, g])
    assert 0.2 < start < 0.65 and j[..., 2].min() > -0.005
