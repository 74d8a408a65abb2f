"""Frames and DCMs (seed §2.2-2.3) checked against independent constructions."""

import numpy as np
import pytest

from navsofe import earth, frames


@pytest.mark.parametrize("roll, pitch, yaw", [(0.3, -0.2, 1.1), (-2.5, 1.2, -3.0), (0.0, 0.0, 0.7)])
def test_body_from_true_is_a_rotation_with_the_seed_elements(roll, pitch, yaw):
    C = frames.dcm_body_from_true(roll, pitch, yaw)
    assert np.allclose(C @ C.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(C), 1.0)
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    # the legible elements of seed eq 2.10
    assert np.isclose(C[0, 0], cp * sy) and np.isclose(C[0, 1], cp * cy) and np.isclose(C[0, 2], sp)
    assert np.isclose(C[1, 0], sr * sp * sy + cr * cy) and np.isclose(C[1, 1], sr * sp * cy - cr * sy)
    assert np.isclose(C[1, 2], -sr * cp) and np.isclose(C[2, 2], -cr * cp)
    assert np.isclose(C[2, 0], cr * sp * sy - sr * cy)
    # the OCR-resolved element (3,2): + sin(roll) sin(yaw), required by orthogonality
    assert np.isclose(C[2, 1], cr * sp * cy + sr * sy)
    assert np.allclose(frames.euler_from_dcm_body_from_true(C), (roll, pitch, yaw))


def test_body_axes_point_where_the_seed_says():
    # level, yaw 0: nose along true y (north when alpha = 0), right wing east, z down
    C = frames.dcm_body_from_true(0.0, 0.0, 0.0)
    assert np.allclose(C.T @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(C.T @ [0, 1, 0], [1, 0, 0])
    assert np.allclose(C.T @ [0, 0, 1], [0, 0, -1])
    # nose-up pitch gives the nose an up component; right-wing-down roll a down component
    assert frames.dcm_body_from_true(0.0, 0.1, 0.0).T[2, 0] > 0
    assert frames.dcm_body_from_true(0.1, 0.0, 0.0).T[2, 1] < 0


def test_litton_from_nav_columns_are_east_north_up_in_litton_axes():
    lat, lon = np.radians(32.7), np.radians(-117.2)
    C = frames.dcm_litton_from_nav(lat, lon)
    # independent: finite differences of the GPS ECEF position on the ellipsoid, mapped to Litton axes
    r0 = earth.geodetic_to_ecef(lat, lon, 0.0)
    up = earth.geodetic_to_ecef(lat, lon, 1.0) - r0
    north = earth.geodetic_to_ecef(lat + 1e-7, lon, 0.0) - r0
    east = earth.geodetic_to_ecef(lat, lon + 1e-7, 0.0) - r0
    for col, v in zip(range(3), (east, north, up), strict=True):
        v_l = frames.DCM_LITTON_FROM_GPS @ (v / np.linalg.norm(v))
        assert np.allclose(C[:, col], v_l, atol=1e-6)
    # Litton Y along the spin axis, Z toward Greenwich on the equator (seed §2.2.1)
    assert np.allclose(frames.DCM_LITTON_FROM_GPS @ [0, 0, 1], [0, 1, 0])
    assert np.allclose(frames.DCM_LITTON_FROM_GPS @ [1, 0, 0], [0, 0, 1])
    assert np.allclose(frames.dcm_gps_from_nav(lat, lon), frames.DCM_GPS_FROM_LITTON @ C)
    # C_g^n: its rows are the east, north and up unit vectors in GPS ECEF (vectorised over points)
    g = frames.dcm_nav_from_gps(np.array([lat, -0.3]), np.array([lon, 2.0]))
    assert g.shape == (2, 3, 3) and np.array_equal(g[0], frames.dcm_gps_from_nav(lat, lon).T)
    for row, v in zip(g[0], (east, north, up), strict=True):
        assert np.allclose(row, v / np.linalg.norm(v), atol=1e-6)


def test_true_frame_and_spin_axis_row():
    a = 0.4
    Cn = frames.dcm_nav_from_true(a)
    assert np.allclose(Cn @ [1, 0, 0], [np.cos(a), np.sin(a), 0])  # counter-clockwise by alpha
    lat = np.radians(45.0)
    Ctl = frames.dcm_litton_from_true(lat, 0.3, a)
    # earth rate in true axes (seed eq 3.3): the second row, magnitude 1, up component sin(lat)
    w = Ctl[1, :]
    assert np.isclose(np.linalg.norm(w), 1.0) and np.isclose(w[2], np.sin(lat))
    assert np.allclose(Cn @ w, [0, np.cos(lat), np.sin(lat)])


def test_vectorised_shapes_and_skew():
    C = frames.dcm_body_from_true(np.zeros(5), np.linspace(0, 1, 5), 0.2)
    assert C.shape == (5, 3, 3)
    v = np.array([1.0, -2.0, 0.5])
    u = np.array([0.3, 0.1, -0.7])
    assert np.allclose(frames.skew(v) @ u, np.cross(v, u))
    assert np.allclose(np.eye(3) + frames.small_angle_matrix(v * 1e-6), np.eye(3) - frames.skew(v * 1e-6))


@pytest.mark.parametrize("roll, pitch, yaw", [(0.3, -0.2, 1.1), (-2.5, 1.2, -3.0), (np.pi, 0.0, np.pi)])
def test_euler321_is_the_product_of_the_three_rotations(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    r1 = np.array([[1, 0, 0], [0, cr, sr], [0, -sr, cr]])
    r2 = np.array([[cp, 0, -sp], [0, 1, 0], [sp, 0, cp]])
    r3 = np.array([[cy, sy, 0], [-sy, cy, 0], [0, 0, 1]])
    np.testing.assert_allclose(frames.dcm_euler321(roll, pitch, yaw), r1 @ r2 @ r3, atol=1e-15)
    assert frames.dcm_euler321(np.zeros(4), np.zeros(4), np.ones(4)).shape == (4, 3, 3)


@pytest.mark.parametrize("phi", [[0.3, -0.2, 1.1], [1e-9, 2e-9, -1e-9], [0.0, 0.0, 0.0], [0.0, np.pi / 2, 0.0]])
def test_dcm_from_rotation_vector_matches_the_quaternion_of_the_same_rotation(phi):
    from navsofe.trajectory.strapdown import dcm_from_quat, quat_from_rotvec

    c = frames.dcm_from_rotation_vector(phi)
    np.testing.assert_allclose(c, dcm_from_quat(quat_from_rotvec(np.asarray(phi))), atol=1e-15)
    np.testing.assert_allclose(c @ np.asarray(phi), phi, atol=1e-15)  # the axis is fixed
