"""``bullet-therapy export FILE.npz --opensim``: a session's shoulder state as an OpenSim ``.mot``.

The file drives the three humerus coordinates of an OpenSim shoulder model, with the
column names of the Delft-lineage thoracoscapular model (Seth et al. 2019, whose
``GlenoHumeral`` joint has the coordinates ``plane_elv``, ``shoulder_elv``, ``axial_rot``)::

    sub-01_task-A_run-1
    version=1
    nRows=2
    nColumns=4
    inDegrees=yes
    endheader
    time<TAB>plane_elv<TAB>shoulder_elv<TAB>axial_rot
    0<TAB>0<TAB>90<TAB>0
    0.01<TAB>0.5<TAB>90<TAB>0

Angles are in degrees (``inDegrees=yes``), time in seconds from the session start. What the
three angles mean, and how a left arm is put on OpenSim's right-arm models, is the docstring
of :func:`opensim_coordinates`. By default the estimated state ``alpha_hat_deg`` is written
(``which="true"`` or ``"ref"`` for the simulated arm's true state or the robot's reference).

OpenSim does not accept NaN in a motion (its interpolation and inverse kinematics propagate
or refuse it), so a sample whose time or any of the three angles is not finite is **dropped**,
never filled in: OpenSim interpolates across the gap between the neighbouring samples, and
the file says nothing the session did not measure. A session with no finite sample at all is
refused (BadInput, exit status 2). The file is written beside the session as ``<stem>.mot``,
atomically (complete or not at all).

>>> import tempfile, numpy as np
>>> from bullet_therapy.storage.session_file import empty_arrays, example_metadata, write_session
>>> tmp = tempfile.TemporaryDirectory()
>>> a = empty_arrays(np.arange(-90, 91, 4.0), np.arange(-20, 161, 4.0), np.arange(0, 145, 4.0), n=2)
>>> a["t"] = np.array([0.0, 0.01]); a["alpha_hat_deg"] = np.array([[0.0, 0.0, 90.0], [0.0, 0.5, 90.0]])
>>> path = write_session(f"{tmp.name}/sub-01_task-free_run-1.npz", a, example_metadata())
>>> mot = export_opensim(path)
>>> mot.name
'sub-01_task-free_run-1.mot'
>>> mot.read_text().splitlines()[-1].split()
['0.01', '0.5', '90', '0']
>>> tmp.cleanup()
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from ..errors import BadInput
from .session_file import read_session
from ..shoulder import SIDES

__all__ = ["MOT_COLUMNS", "STATES", "opensim_coordinates", "export_opensim"]

#: The ``.mot`` columns: time, then the model's coordinates in their joint order.
MOT_COLUMNS = ("time", "plane_elv", "shoulder_elv", "axial_rot")

#: ``which`` -> the session's state array.
STATES = {"hat": "alpha_hat_deg", "true": "alpha_true_deg", "ref": "alpha_ref_deg"}

#: Our [AR, PE, SE] columns in the model's coordinate order (plane_elv, shoulder_elv, axial_rot).
_ORDER = [1, 2, 0]


def opensim_coordinates(alpha_deg, side="left"):
    """``[plane_elv, shoulder_elv, axial_rot]`` (deg) of a right-arm OpenSim shoulder model
    for our shoulder state ``alpha = [AR, PE, SE]`` (deg); shape (3,) or (N, 3) like the input.

    **Formulae.** ``plane_elv = PE``, ``shoulder_elv = SE``, ``axial_rot = AR``, for either
    side: a reordering, no sign change and no offset. Why, term by term:

    * **Frames.** Our shoulder frame is the ISB thorax frame (x anterior, y superior, z to the
      subject's right), the same axes as OpenSim's ground and thorax frames, and our
      right-arm humerus orientation is the ISB thoracohumeral Y-X'-Y'' sequence,
      ``R = R_y(PE) R_x(-SE) R_y(AR)``. The model's three coordinates are taken to be that
      same ISB sequence (Wu et al. 2005), ``R = R_y(plane_elv) R_x(-shoulder_elv)
      R_y(axial_rot)``, their joint axes along (or, in the published models, within a few
      degrees of) the thorax's +y, -x and the humerus's +y.
    * **Zero pose.** All zero: the arm hanging at the side, the forearm (elbow flexed 90 deg)
      pointing forward, in the sagittal plane.
    * **Signs.** ``plane_elv`` 0 = elevation in the frontal plane (abduction), 90 = forward
      flexion, 30-40 = the scapular plane, negative = behind the frontal plane; positive is
      a right-hand rotation about the thorax's +y (up) for the right arm. ``shoulder_elv``
      positive = the arm raised away from the side (a rotation about -x', as ISB's Y-X-Y
      elevation is negative about +x'; 90 = horizontal). ``axial_rot`` positive = internal
      rotation (right-hand rule about the humerus's long axis pointing to the shoulder;
      the forearm swings medially).
    * **Left arm.** OpenSim's shoulder models are right arms; a left arm is put on the model
      as its mirror image through the sagittal plane, ``M = diag(1, 1, -1)``. Our left arm is
      by definition ``R_left = M R_right(alpha) M``, so its mirror image
      ``M R_left M = R_right(alpha)`` is the right arm at the *same* alpha: positive PE, SE
      and AR keep their anatomical meaning on both sides, and none changes sign. (Reading a
      left humerus's orientation in the thorax frame with the right-arm sequence instead, as
      though it were a right arm, would give ``M R M = R_y(-PE) R_x(SE) R_y(-AR)``, i.e. all
      three angles negated (SE read as a depression): that is what the mirror avoids. A
      mirrored left-arm model, e.g. the ``_l`` coordinates of a bilateral model built by
      reflecting the right arm, takes the same values.)
    * **Scapula.** These are *thoracohumeral* angles: the humerus relative to the thorax,
      with everything the clavicle and scapula contribute included. Nothing here measures
      the shoulder girdle; the file assumes it follows its usual scapulohumeral rhythm. In a
      model whose humerus coordinates are thoracohumeral with the girdle coupled to them by a
      rhythm (Holzbaur et al. 2005: ``elv_angle``, ``shoulder_elv``, ``shoulder_rot``) the
      values are the humerus pose exactly. In Seth et al.'s thoracoscapular model, whose
      ``plane_elv``, ``shoulder_elv``, ``axial_rot`` are glenohumeral (humerus relative to
      the scapula), they are the humerus pose exactly only while the glenohumeral joint's
      parent frame is aligned with the thorax (an assumption to check against the model's
      scapula rest pose); with the girdle moving, treat them as thoracohumeral targets (e.g.
      inverse kinematics against the humerus orientation) rather than joint values.
    * **Holzbaur's axial rotation.** Holzbaur's model undoes the plane of elevation after
      elevating (its coupled ``shoulder1_r2 = -elv_angle``), so its axial rotation is counted
      from a different zero: ``elv_angle = PE``, ``shoulder_elv = SE``,
      ``shoulder_rot = AR + PE``.

    Near SE = 0 (gimbal lock) PE and AR are not separable and only ``PE + AR`` defines the
    pose; the values are passed through as the estimator reported them (it holds PE there).
    No range check: the state is what was measured. Raises ValueError for a bad ``side``
    or shape.

    >>> opensim_coordinates([10.0, 30.0, 90.0]).tolist()
    [30.0, 90.0, 10.0]
    """
    if side not in SIDES:
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")
    alpha = np.asarray(alpha_deg, dtype=float)
    if alpha.shape[-1:] != (3,) or alpha.ndim > 2:
        raise ValueError(f"shoulder state: expected [AR, PE, SE] of shape (3,) or (N, 3), got {alpha.shape}")
    # The same for both sides: the left arm's mirror image is the right arm at the same alpha.
    return alpha[..., _ORDER].copy()


def _fmt(v):
    """Shortest text that reads back as the same float64 (``0.01``, ``90``)."""
    return str(int(v)) if v == int(v) and abs(v) < 1e15 else repr(float(v))


def export_opensim(path, which="hat", out=None):
    """Write the shoulder state of the session file ``path`` as an OpenSim motion (default
    ``<stem>.mot`` beside it); returns the path written.

    ``which``: ``"hat"`` (the estimate, default), ``"true"`` or ``"ref"``. Samples with a
    non-finite time or angle are dropped (module docstring). Raises SessionFileError for a
    broken session file, BadInput when no sample is finite, ValueError for a bad ``which``.
    """
    if which not in STATES:
        raise ValueError(f"which: expected one of {', '.join(map(repr, STATES))}, got {which!r}")
    s = read_session(path)
    key = STATES[which]
    alpha = np.asarray(s.arrays[key], dtype=float).reshape(-1, 3)
    t = np.asarray(s.t, dtype=float).reshape(-1)
    keep = np.isfinite(t) & np.all(np.isfinite(alpha), axis=1)
    if not np.any(keep):
        raise BadInput(f"{path}: {key}: no sample with a finite time and state to export")
    coords = opensim_coordinates(alpha[keep], side=s.metadata["side"])
    rows = np.column_stack([t[keep], coords])
    target = Path(out) if out is not None else Path(path).with_suffix(".mot")
    buf = io.StringIO()
    buf.write(f"{target.stem}\nversion=1\nnRows={len(rows)}\nnColumns={len(MOT_COLUMNS)}\n"
              "inDegrees=yes\nendheader\n")
    buf.write("\t".join(MOT_COLUMNS) + "\n")
    for row in rows.tolist():
        buf.write("\t".join(_fmt(v) for v in row) + "\n")
    target.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(target, buf.getvalue().encode("utf-8"))
    return target
