"""The one-point formulas of navsofe.ins.point against the array functions they stand for."""

import numpy as np

from navsofe import earth, frames
from navsofe.ins import point
from navsofe.trajectory.strapdown import dcm_from_quat, quat_from_dcm, quat_from_rotvec


def test_point_formulas_equal_the_array_functions():
    rng = np.random.default_rng(3)
    for _ in range(20):
        lat, lon, alt = rng.uniform(-1.4, 1.4), rng.uniform(-3, 3), rng.uniform(-100, 9000)
        wander = rng.uniform(-3, 3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v, d = rng.normal(size=3) * 50, rng.normal(size=3) * 20
        assert np.allclose(point.radii(lat), (earth.meridian_radius(lat), earth.transverse_radius(lat)), rtol=1e-15)
        c_tn = frames.dcm_nav_from_true(wander)
        np.testing.assert_allclose(point.dcm_nav_from_true(wander), c_tn, atol=1e-15)
        np.testing.assert_allclose(point.dcm_body_to_nav(q, wander), c_tn @ dcm_from_quat(q), atol=1e-15)
        np.testing.assert_allclose(point.rotate_wander(v, wander), c_tn @ v, atol=1e-12)
        np.testing.assert_allclose(point.llh_offset(lat, lon, alt, d), earth.llh_offset(lat, lon, alt, d), rtol=1e-15)
        np.testing.assert_allclose(point.enu_offset(lat + 1e-6, lon - 2e-6, alt + 3, lat, lon, alt),
                                   earth.enu_offset(lat + 1e-6, lon - 2e-6, alt + 3, lat, lon, alt), rtol=1e-12)
        np.testing.assert_allclose(point.skew(v), frames.skew(v), atol=0)
        phi = rng.normal(size=3) * 10.0 ** rng.uniform(-9, 0)
        np.testing.assert_allclose(point.dcm_from_rotation_vector(phi), frames.dcm_from_rotation_vector(phi),
                                   atol=1e-15)
        c = dcm_from_quat(q)
        np.testing.assert_allclose(point.quat_from_dcm(c), quat_from_dcm(c), atol=1e-15)
        # q(phi) (x) q is exp([phi x]) C
        np.testing.assert_allclose(dcm_from_quat(point.rotate_quat(q, phi)),
                                   frames.dcm_from_rotation_vector(phi) @ c, atol=1e-14)
        np.testing.assert_allclose(point.rotate_quat(np.array([1.0, 0, 0, 0]), phi), quat_from_rotvec(phi),
                                   atol=1e-16)
        c_bn = c_tn @ c
        np.testing.assert_allclose(point.euler_from_dcm_bn(c_bn),
                                   frames.euler_from_dcm_body_from_true(c_bn.T), atol=1e-15)
        np.testing.assert_allclose(point.earth_rate_plus_transport(lat, alt, v),
                                   earth.earth_rate_nav(lat) + earth.transport_rate_nav(lat, alt, v), rtol=1e-14)
