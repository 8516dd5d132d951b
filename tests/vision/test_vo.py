"""StereoVO on synthetic landmarks seen by a camera of known motion: the guided path, the
jump check, the reference kept after a failure (issue 12, defect 4), and the disparity offset
estimated from the motion."""

from types import SimpleNamespace

import numpy as np

from tests.helpers.vision import CAL, SINGLES, WORLD, T_world_cam, frame
from vtr_cli.geometry import invert, rotation_angle
from vtr_cli.vision.vo import MAX_JUMP_M, StereoVO


def run(frames) -> tuple[StereoVO, list]:
    vo = StereoVO(CAL)
    out = []
    for pts in frames:
        r = vo.track(pts)
        out.append(r)
        if r.tracked:
            vo.set_reference(r.points, r.T_world_cam)
    return vo, out


def test_the_guided_path_tracks_where_a_global_ratio_test_finds_nothing():
    _, out = run([frame(T_world_cam(k)) for k in range(2)])
    assert not out[1].tracked  # no motion prior yet: the global ratio test sees only twins
    # one step without twins gives the motion; from then on the prior guides the search
    vo, out = run([frame(T_world_cam(k), SINGLES if k < 2 else None) for k in range(5)])
    for k in range(2, 5):
        assert out[k].tracked and out[k].inliers > 200
        err = invert(T_world_cam(k)) @ out[k].T_world_cam
        assert np.linalg.norm(err[:3, 3]) < 1e-3 and rotation_angle(err[:3, :3]) < 1e-4


def test_a_failed_frame_does_not_become_the_reference():
    """Frame 3 is blank: it fails; frame 4 still tracks against frame 2 (defect 4: the blank
    frame became the reference and the next frame failed too)."""
    blank = np.zeros(len(WORLD), bool)
    frames = [frame(T_world_cam(k), SINGLES if k < 2 else blank if k == 3 else None)
              for k in range(7)]  # no twins at first: the first step gives the motion
    vo, out = run(frames)
    assert [r.tracked for r in out] == [True, True, True, False, True, True, True]
    assert vo.failures == 1
    err = invert(T_world_cam(6)) @ out[6].T_world_cam
    assert np.linalg.norm(err[:3, 3]) < 1e-3


def test_the_jump_check_widens_with_the_frames_lost():
    vo, _ = run([frame(T_world_cam(k), SINGLES) for k in range(3)])
    prior = T_world_cam(3)
    far = prior.copy()
    far[0, 3] += MAX_JUMP_M + 0.5 + 0.1  # beyond the jump plus the 0.5 m step
    near = prior.copy()
    near[0, 3] += MAX_JUMP_M + 0.5 - 0.1
    assert vo.plausible(near, prior) and not vo.plausible(far, prior)
    vo._lost = 1  # one frame lost since: twice the allowance
    assert vo.plausible(far, prior)
    turned = prior.copy()
    c, s = np.cos(0.5), np.sin(0.5)
    turned[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]  # 29 deg about the vertical
    vo._lost = 0
    assert not vo.plausible(turned, prior)
    assert not vo.plausible(np.full((4, 4), np.nan), prior)


def test_a_disparity_offset_is_estimated_from_the_motion():
    """A rig whose disparities all read 0.3 px short (on KITTI's images, tracked through
    vtr's and independent matchers alike: 0.2-0.4 px): the landmarks (disparity 2.4-15 px
    here) lie 2-14 % too far, and a VO that takes them as they are finds each forward step
    several % long. Near and far landmarks disagree about the step unless the offset is
    corrected: the VO finds it, and the path's length comes out within the issue's 1 %."""
    frames = [frame(T_world_cam(k), SINGLES, offset_px=0.3) for k in range(12)]
    vo, out = run(frames)
    assert all(r.tracked for r in out)
    assert abs(vo.disparity_offset_px - 0.3) < 0.01  # exact data: the bias is all there is
    travelled = np.linalg.norm(T_world_cam(11)[:3, 3])
    err = np.linalg.norm(out[-1].T_world_cam[:3, 3] - T_world_cam(11)[:3, 3])
    assert err < 0.01 * travelled
    # the points handed out (teach's keyframes) carry the corrected depths
    exact = frame(T_world_cam(11), SINGLES)
    assert np.allclose(out[-1].points.xyz, exact.xyz, rtol=0.01)


def test_exact_disparities_leave_the_offset_at_zero_and_a_parked_camera_learns_nothing():
    vo, out = run([frame(T_world_cam(k), SINGLES) for k in range(6)])
    assert abs(vo.disparity_offset_px) < 0.01
    # parked: the same view again and again says nothing about depth, whatever the offset
    vo, out = run([frame(T_world_cam(0), SINGLES, offset_px=0.3) for _ in range(6)])
    assert all(r.tracked for r in out) and abs(vo.disparity_offset_px) < 0.01


def test_the_global_match_of_fewer_than_two_landmarks_is_none():
    """Review 6: the two nearest landmarks come from cv2.batchDistance (K = 2), which gives one
    column when there is one landmark and none when there is none: indexing the second
    raised IndexError. knnMatch, which it replaced, gave no pair that passes the ratio test
    (no second nearest): no matches, and so now."""
    vo = StereoVO(CAL)
    pts = frame(T_world_cam(0))
    assert len(pts) > 2
    for n in (0, 1):  # the match reads only the descriptors
        ri, ci = vo._global_matches(SimpleNamespace(desc=pts.desc[:n]), pts)
        assert ri.size == ci.size == 0
    ri, ci = vo._global_matches(pts, SimpleNamespace(desc=pts.desc[:0]))
    assert ri.size == ci.size == 0
