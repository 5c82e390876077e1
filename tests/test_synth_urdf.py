"""The shipped humanoid URDF: read, converted for pytorch-kinematics, Euler angles of its joints."""

import math

import numpy as np
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from egogeom.synth.humanoid import SPHERICAL_JOINTS, humanoid_urdf
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.urdf import quat_to_euler_xyz, read_urdf


def test_urdf_is_read_without_nul_and_converted():
    assert "\x00" not in read_urdf()
    assert 'type="spherical"' in read_urdf()
    text = humanoid_urdf()
    assert "spherical" not in text and "\x00" not in text
    fk = HumanoidFK()
    names = fk.chain.get_joint_parameter_names()
    assert len(names) == 3 * len(SPHERICAL_JOINTS) + 4 == 28


def _euler_matrix(e):
    a, b, c = e
    return Rotation.from_euler("XYZ", [a, b, c]).as_matrix()  # intrinsic x, y, z


@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_quat_to_euler_xyz_reproduces_rotation(q):
    q = torch.tensor(q, dtype=torch.float64)
    e = quat_to_euler_xyz(q).numpy()
    qn = (q / q.norm()).numpy()
    ref = Rotation.from_quat([qn[1], qn[2], qn[3], qn[0]]).as_matrix()
    np.testing.assert_allclose(_euler_matrix(e), ref, atol=1e-9)


@given(
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
    st.sampled_from([math.pi / 2, -math.pi / 2]),
)
def test_quat_to_euler_xyz_at_gimbal_lock(a, c, b):
    R = Rotation.from_euler("XYZ", [a, b, c])
    x, y, z, w = R.as_quat()
    e = quat_to_euler_xyz(torch.tensor([w, x, y, z], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(_euler_matrix(e), R.as_matrix(), atol=1e-7)
