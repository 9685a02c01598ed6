"""The on-screen hand controllers' pose maths: deflection in the hand-controller frame, clipping, release."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from workstation_ui.model.hand_controllers import (
    FlyToTarget,
    HandControllerGizmo,
    deflection,
    quat_multiply,
    quat_to_matrix,
    relative_rotvec,
)


def axis_angle(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * a)])


# A hand-controller frame turned well away from the world's axes (yaw, then a tilt about a skew axis).
ROTATED = quat_multiply(axis_angle((0, 0, 1), 2.0), axis_angle((1, 1, 0), 0.7))
ANCHOR = (1.0, -2.0, 3.0, *ROTATED)


def displaced(local: tuple[float, float, float], pose: tuple = ANCHOR) -> np.ndarray:
    """A point ``local`` metres from the anchor, in the anchor's axes, as world coordinates."""
    return np.asarray(pose[:3]) + quat_to_matrix(pose[3:]) @ np.asarray(local)


def test_quat_to_matrix_agrees_with_mujoco() -> None:
    expected = np.empty(9)
    mujoco.mju_quat2Mat(expected, ROTATED)
    np.testing.assert_allclose(quat_to_matrix(ROTATED), expected.reshape(3, 3), atol=1e-12)


def test_a_7_5_cm_drag_along_the_frame_x_is_half_deflection_for_an_fts_arm_in_a_rotated_frame() -> None:
    v, w = deflection(ANCHOR, displaced((0.075, 0.0, 0.0)), ROTATED, "fts_left")
    np.testing.assert_allclose(v, (0.5, 0.0, 0.0), atol=1e-12)
    assert w == (0.0, 0.0, 0.0)
    # The same drag along the world's x is not along this frame's x.
    v_world, _ = deflection(ANCHOR, np.asarray(ANCHOR[:3]) + (0.075, 0.0, 0.0), ROTATED, "fts_left")
    assert abs(v_world[0] - 0.5) > 0.1


def test_the_rms_full_scale_is_ten_times_longer() -> None:
    v, _ = deflection(ANCHOR, displaced((0.0, -0.075, 0.75)), ROTATED, "rms")
    np.testing.assert_allclose(v, (0.0, -0.05, 0.5), atol=1e-12)


def test_rotation_deflection_is_the_rotation_vector_in_the_frame_over_30_degrees() -> None:
    turned = quat_multiply(ROTATED, axis_angle((0, 0, 1), math.radians(15.0)))  # about the frame's own z
    _, w = deflection(ANCHOR, ANCHOR[:3], turned, "fts_right")
    np.testing.assert_allclose(w, (0.0, 0.0, 0.5), atol=1e-9)
    _, w_neg = deflection(ANCHOR, ANCHOR[:3], -turned, "fts_right")  # -q is the same rotation
    np.testing.assert_allclose(w_neg, w, atol=1e-9)
    tilted = quat_multiply(ROTATED, axis_angle((1, 0, 0), math.radians(-6.0)))
    np.testing.assert_allclose(deflection(ANCHOR, ANCHOR[:3], tilted, "rms")[1], (-0.2, 0.0, 0.0), atol=1e-9)


def test_relative_rotvec_matches_the_matrix_definition() -> None:
    other = quat_multiply(axis_angle((0.3, -1, 0.2), 1.1), ROTATED)
    rel = quat_to_matrix(ROTATED).T @ quat_to_matrix(other)
    rv = relative_rotvec(ROTATED, other)
    angle = np.linalg.norm(rv)
    assert angle == pytest.approx(math.acos((np.trace(rel) - 1) / 2), abs=1e-9)
    np.testing.assert_allclose(rel @ rv, rv, atol=1e-9)  # the axis is the one R_from^T R_to leaves alone


def test_deflections_clip_per_axis_to_one() -> None:
    v, w = deflection(ANCHOR, displaced((1.0, -0.03, -2.0)), quat_multiply(ROTATED, axis_angle((0, 1, 0), 1.5)),
                      "fts_left")
    np.testing.assert_allclose(v, (1.0, -0.2, -1.0), atol=1e-12)
    np.testing.assert_allclose(w, (0.0, 1.0, 0.0), atol=1e-12)


def test_the_gizmo_is_spring_centred_on_the_anchor_it_was_grabbed_at() -> None:
    g = HandControllerGizmo()
    g.drag(displaced((0.075, 0, 0)), ROTATED)
    assert g.v == (0.0, 0.0, 0.0) and not g.dragging  # nothing to fly: no anchor, no arm
    g.set_anchor(ANCHOR, "fts_left")
    g.grab()
    g.drag(displaced((0.075, 0, 0)), ROTATED)
    assert g.v == pytest.approx((0.5, 0.0, 0.0))
    # The arm moves under the held controller; the deflection stays what the hand holds (a rate command).
    g.set_anchor(tuple(displaced((0.05, 0, 0))) + tuple(ROTATED), "fts_left")
    g.drag(displaced((0.075, 0, 0)), ROTATED)
    assert g.v == pytest.approx((0.5, 0.0, 0.0))
    g.release()
    assert (g.v, g.w, g.dragging) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)
    # An update without a start (a missed message) grabs at the current anchor.
    g.drag(displaced((0.075 + 0.05, 0, 0)), ROTATED)
    assert g.dragging and g.v == pytest.approx((0.5, 0.0, 0.0))


def test_changing_arm_or_losing_the_anchor_lets_go() -> None:
    g = HandControllerGizmo()
    g.set_anchor(ANCHOR, "fts_left")
    g.drag(displaced((0.03, 0, 0)), ROTATED)
    g.set_anchor(ANCHOR, "rms")
    assert not g.dragging and g.v == (0.0, 0.0, 0.0)
    g.drag(displaced((0.03, 0, 0)), ROTATED)
    assert g.v == pytest.approx((0.02, 0.0, 0.0))
    g.set_anchor(ANCHOR, None)
    assert not g.active and g.v == (0.0, 0.0, 0.0)


def test_a_degenerate_pose_from_the_browser_keeps_the_last_deflection() -> None:
    g = HandControllerGizmo()
    g.set_anchor(ANCHOR, "fts_left")
    g.drag(displaced((0.03, 0, 0)), ROTATED)
    g.drag(displaced((0.06, 0, 0)), (0.0, 0.0, 0.0, 0.0))
    assert g.v == pytest.approx((0.2, 0.0, 0.0))


def test_a_fly_to_target_is_normalised_and_refuses_nonsense() -> None:
    t = FlyToTarget.of((1, 2, 3), (2.0, 0.0, 0.0, 0.0))
    assert t.position == (1.0, 2.0, 3.0) and t.wxyz == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="normalised"):
        FlyToTarget.of((1, 2, 3), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="not finite"):
        FlyToTarget.of((math.nan, 2, 3), (1, 0, 0, 0))
