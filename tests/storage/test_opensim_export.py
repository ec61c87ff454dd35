"""The OpenSim export (issue 15): the angle mapping checked against an independent Euler
decomposition, and a real session written as ``.mot`` and read back by OpenSim itself."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bullet_therapy.errors import BadInput
from bullet_therapy.storage.opensim import MOT_COLUMNS, export_opensim, opensim_coordinates
from bullet_therapy.storage.session_file import empty_arrays, example_metadata, write_session
from bullet_therapy.shoulder import shoulder_rotation

MIRROR = np.diag([1.0, 1.0, -1.0])


def _wrap(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def model_angles_from_matrix(R_right):
    """Independent reading of a right-arm humerus orientation (thorax frame: x anterior,
    y up, z right) as the model's ISB Y-X'-Y'' coordinates: ``R = R_y(plane_elv)
    R_x(-shoulder_elv) R_y(axial_rot)``. scipy returns the middle angle in [0, 180]; the
    model's elevation is its negative, so take the other branch of the proper Euler angles,
    (a + 180, -b, c + 180)."""
    a, b, c = Rotation.from_matrix(R_right).as_euler("YXY", degrees=True)
    return np.array([_wrap(a + 180.0), b, _wrap(c + 180.0)])


def humerus_axis(R):
    """Unit vector from the GH centre to the elbow."""
    return R @ np.array([0.0, -1.0, 0.0])


POSES = [
    [0.0, 35.0, 90.0],      # elevation in the scapular plane
    [0.0, 0.0, 60.0],       # abduction
    [0.0, 90.0, 120.0],     # forward flexion
    [45.0, 0.0, 90.0],      # internal rotation, abducted
    [-70.0, 40.0, 30.0],
    [20.0, -15.0, 140.0],
    [-30.0, 150.0, 75.0],
]


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("alpha", POSES)
def test_mapping_matches_euler_decomposition(alpha, side):
    R = shoulder_rotation(alpha, side=side)
    # OpenSim's models are right arms: a left arm goes on as its sagittal mirror image.
    R_right = MIRROR @ R @ MIRROR if side == "left" else R
    expected = model_angles_from_matrix(R_right)
    got = opensim_coordinates(alpha, side=side)
    np.testing.assert_allclose(_wrap(got - expected), 0.0, atol=1e-9)


def test_hand_worked_poses():
    # Scapular plane, 90 deg elevation: the right humerus points 35 deg forward of lateral,
    # horizontally; the left one is its mirror image (medial component -z is lateral for it).
    d_r = humerus_axis(shoulder_rotation([0, 35, 90], side="right"))
    np.testing.assert_allclose(d_r, [np.sin(np.radians(35)), 0, np.cos(np.radians(35))], atol=1e-12)
    d_l = humerus_axis(shoulder_rotation([0, 35, 90], side="left"))
    np.testing.assert_allclose(d_l, MIRROR @ d_r, atol=1e-12)
    np.testing.assert_allclose(opensim_coordinates([0, 35, 90], "left"), [35, 90, 0])
    # Pure axial rotation at the side: a rotation about the vertical only, forearm (+x of
    # the humerus frame) swung medially (towards -z on the right) for positive = internal.
    R = shoulder_rotation([30, 0, 0], side="right")
    forearm = R @ np.array([1.0, 0, 0])
    assert forearm[2] < 0
    np.testing.assert_allclose(opensim_coordinates([30, 0, 0], "right"), [0, 0, 30])
    # Zero pose: everything zero, the identity.
    np.testing.assert_allclose(shoulder_rotation([0, 0, 0], side="left"), np.eye(3))
    np.testing.assert_allclose(opensim_coordinates([0, 0, 0]), [0, 0, 0])


def test_left_arm_read_without_mirror_would_flip_signs():
    """Why the mirror: the left humerus read directly with the right-arm sequence gives all
    three angles negated (M R M = R_y(-PE) R_x(SE) R_y(-AR): SE read as a depression)."""
    alpha = [25.0, 40.0, 70.0]
    raw = Rotation.from_matrix(shoulder_rotation(alpha, side="left")).as_euler("YXY", degrees=True)
    np.testing.assert_allclose(raw, [-40.0, 70.0, -25.0], atol=1e-9)


def test_batch_and_bad_input():
    batch = np.array(POSES)
    out = opensim_coordinates(batch, side="left")
    assert out.shape == (len(POSES), 3)
    np.testing.assert_allclose(out, batch[:, [1, 2, 0]])
    with pytest.raises(ValueError, match="side"):
        opensim_coordinates([0, 0, 0], side="middle")
    with pytest.raises(ValueError, match="shape"):
        opensim_coordinates([0, 0])


def _session(tmp_path, alpha_hat, t=None, side="left"):
    n = len(alpha_hat)
    a = empty_arrays(np.arange(-90, 91, 4.0), np.arange(-20, 161, 4.0), np.arange(0, 145, 4.0), n=n)
    a["t"] = np.arange(n) * 0.01 if t is None else np.asarray(t, float)
    a["alpha_hat_deg"] = np.asarray(alpha_hat, float)
    a["alpha_true_deg"] = np.asarray(alpha_hat, float) + 1.0
    # no press is read where the state is lost (a session file refuses a press without a state)
    a["intensity"] = np.where(np.all(np.isfinite(a["alpha_hat_deg"]), axis=1), 0.0, np.nan)
    return write_session(tmp_path / "sub-01_task-free_run-1.npz", a, example_metadata(side=side))


STATES = [[0.0, 0.0, 90.0], [5.0, 10.0, 91.5], [np.nan, np.nan, np.nan], [-12.25, 35.0, 100.0],
          [30.0, 60.0, 120.0]]


def test_mot_text(tmp_path):
    path = _session(tmp_path, STATES)
    mot = export_opensim(path)
    assert mot == path.with_suffix(".mot")
    lines = mot.read_text().splitlines()
    i = lines.index("endheader")
    assert lines[:i] == [mot.stem, "version=1", "nRows=4", "nColumns=4", "inDegrees=yes"]
    assert lines[i + 1].split("\t") == list(MOT_COLUMNS)
    data = np.array([[float(x) for x in ln.split("\t")] for ln in lines[i + 2:]])
    # The NaN sample (t = 0.02) is dropped, not filled.
    np.testing.assert_allclose(data[:, 0], [0.0, 0.01, 0.03, 0.04])
    np.testing.assert_allclose(data[:, 1:], np.array(STATES)[[0, 1, 3, 4]][:, [1, 2, 0]])
    assert not list(tmp_path.glob(".*.tmp"))
    # which="true" writes the simulated arm's own state.
    true = export_opensim(path, which="true", out=tmp_path / "true.mot")
    assert true.read_text().splitlines()[i + 2].split("\t") == ["0", "1", "91", "1"]
    with pytest.raises(ValueError, match="which"):
        export_opensim(path, which="estimate")
    with pytest.raises(BadInput, match="alpha_ref_deg"):
        export_opensim(path, which="ref")      # NaN-filled in this session: nothing to write


def test_read_back_with_opensim(tmp_path):
    opensim = pytest.importorskip(
        "opensim", reason="the OpenSim Python package (pip install opensim) reads the .mot back")
    path = _session(tmp_path, STATES, side="right")
    mot = export_opensim(path)
    table = opensim.TimeSeriesTable(str(mot))
    assert list(table.getColumnLabels()) == list(MOT_COLUMNS[1:])
    assert table.getNumRows() == 4
    assert table.getNumColumns() == 3
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    np.testing.assert_allclose(list(table.getIndependentColumn()), [0.0, 0.01, 0.03, 0.04])
    expected = opensim_coordinates(np.array(STATES)[[0, 1, 3, 4]], side="right")
    for j, name in enumerate(MOT_COLUMNS[1:]):
        col = table.getDependentColumn(name).to_numpy()
        np.testing.assert_allclose(col, expected[:, j])
    np.testing.assert_allclose(table.getRowAtIndex(3).to_numpy(), [60.0, 120.0, 30.0])
