"""The simulated therapy world: a KUKA LBR iiwa 7 R800 holding a person's arm in a brace.

The PyBullet shell of the project (DESIGN.md sections 1, 6 and 9). It builds the world (the
robot of ``assets/urdf/iiwa7.urdf``, a seated person whose treated arm has a three-joint
glenohumeral joint in the ISB order, so that its joint values *are* the ground-truth shoulder
state, and the brace: a fixed constraint between the flange and the forearm through the
end-effector-to-elbow tie), runs it at 1 kHz under torque control and offers three modes:

- ``therapy``: Cartesian impedance (400 N/m, 20 Nm/rad) with null-space control follows a
  reference in shoulder space: reference -> elbow pose -> flange pose -> robot base frame;
- ``compliant`` (paper Sec. III-C): K = D = 0 with gravity compensation; the simulated person
  moves their own arm along a scripted path with their own joint torques;
- ``hold``: impedance about the flange pose at the moment the mode was entered.

The shoulder state is estimated from the robot's joint encoders (optionally noisy:
``encoder_noise_deg``) through the robot's own numpy kinematics (:mod:`bullet_therapy.iiwa`),
the brace tie and :func:`bullet_therapy.shoulder.shoulder_state` with the GH centre where the
placement says it is, or where :meth:`TherapyWorld.calibrate_shoulder` found it (a SCoRE fit,
:mod:`bullet_therapy.gh_calibration`, of the flange poses during a slow motion about the start
pose); the human model only supplies the ground truth.

>>> w = TherapyWorld(side="left")                              # doctest: +SKIP
>>> w.check_path([[0, 0, 90], [0, 90, 90]])                    # doctest: +SKIP
>>> w.settle([0, 0, 90]); w.step([0, 0, 90], [0, 0, 0])        # doctest: +SKIP
>>> w.estimate(), w.ground_truth()                             # doctest: +SKIP
"""

from __future__ import annotations

import ctypes
import math
from operator import ge as _ge, gt as _gt, sub as _sub, truediv as _truediv
import os
import tempfile
from time import perf_counter as _perf
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import iiwa
from .ik_cache import DISK
from ..impedance import (arm_support_wrench, damping_from_ratio, damping_unit_mass, stiffness,
                        task_inertia, velocity_limit_torque)
from ..gh_calibration import (AMPLITUDE_DEG, CALIBRATION_SPEED_DEG_S, MIN_AMPLITUDE_DEG, CalibrationError,
                             calibration_waypoints, check_calibration, score_fit)
from ..reachability import (MARGIN_DEG, Placement, UnreachableError, check_path as _check_path,
                           densify, flange_pose, ik_restarts)
from ..shoulder import (BraceTie, RANGES_DEG, UPPER_ARM_M, _state_of_one_pose, check_state, elbow_pose,
                       shoulder_frame_to_asl)
from ..tasks import Task


class _Silenced:
    """Send file descriptors 1 and 2 to /dev/null for a while: PyBullet's C code prints
    (its build banner at import, solver messages) straight to them, and the CLI's stdout
    must stay clean."""

    def __init__(self, to=None):
        self._to = to

    def __enter__(self):
        try:
            self._libc = ctypes.CDLL(None)
        except OSError:  # pragma: no cover - not on a libc platform
            self._libc = None
        for stream in (getattr(__import__("sys"), "stdout", None), getattr(__import__("sys"), "stderr", None)):
            try:
                stream.flush()
            except Exception:
                pass
        self._saved = [os.dup(1), os.dup(2)]
        self._devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self._devnull if self._to is None else self._to, 1)
        os.dup2(self._devnull, 2)
        return self

    def __exit__(self, *exc):
        if self._libc is not None:
            self._libc.fflush(None)
        os.dup2(self._saved[0], 1)
        os.dup2(self._saved[1], 2)
        for fd in self._saved + [self._devnull]:
            os.close(fd)
        return False


_C_STDOUT_MOVED = False


def _move_c_stdout_to_stderr():
    """File descriptor 1 becomes stderr; ``sys.stdout`` writes to a copy of the real stdout."""
    global _C_STDOUT_MOVED
    if _C_STDOUT_MOVED:
        return
    sys_ = __import__("sys")
    try:
        sys_.stdout.flush()
        keep = os.dup(1)
        os.dup2(2, 1)
    except (OSError, AttributeError, ValueError):
        return
    sys_.stdout = os.fdopen(keep, "w", buffering=1, encoding="utf-8", errors="replace")
    _C_STDOUT_MOVED = True


with _Silenced():
    import pybullet as p  # noqa: E402

RENDERERS = ("tiny", "auto", "egl")
SOFTWARE_GL = ("llvmpipe", "softpipe", "swrast", "software")


_EGL_GL = {}


def _egl_plugin(cid):
    """Load PyBullet's EGL renderer plugin into client ``cid``: (plugin id or -1, the GL
    renderer's name it printed on stdout)."""
    import pkgutil
    import tempfile as _tf

    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        return -1, ""
    with _tf.TemporaryFile() as said:
        with _Silenced(to=said.fileno()):
            plugin = p.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=cid)
        said.seek(0)
        text = said.read().decode("utf-8", "replace")
    gl = next((line.split("=", 1)[1].strip() for line in text.splitlines()
               if line.startswith("GL_RENDERER=")), "unknown GL")
    return plugin, gl


def _load_egl(cid, keep_software=False):
    """Give DIRECT client ``cid`` an EGL OpenGL context, before any body is loaded (the plugin
    draws only what is loaded after it). Returns the GL renderer's name when it did, else None:
    no EGL here, or a software GL and not ``keep_software`` (on 2 cores Mesa's llvmpipe draws
    our scene in ~15-25 ms, TinyRenderer in ~6 ms).

    Whether the GL is a software one is asked once per process in a throwaway client: an
    unloaded plugin leaves its client drawing black."""
    if not keep_software:
        if "gl" not in _EGL_GL:
            with _Silenced():
                probe = p.connect(p.DIRECT)
            try:
                _EGL_GL["gl"] = _egl_plugin(probe)[1] if probe >= 0 else ""
                if _EGL_GL["gl"] == "unknown GL":
                    _EGL_GL["gl"] = ""
            finally:
                with _Silenced():
                    p.disconnect(physicsClientId=probe)
        gl = _EGL_GL["gl"]
        if not gl or any(w in gl.lower() for w in SOFTWARE_GL):
            return None
    plugin, gl = _egl_plugin(cid)
    return gl if plugin >= 0 else None


__all__ = ["TherapyWorld", "ShoulderCalibration", "CalibrationError", "Placement", "UnreachableError",
           "HumanArm", "ControllerParams", "human_urdf_text", "write_human_urdfs", "assets_dir", "MODES"]

MODES = ("therapy", "compliant", "hold")
DT = 0.001


def assets_dir():
    """The assets folder: the repository's ``assets/`` beside the package if it exists,
    else the installed copy inside the package."""
    package = Path(__file__).resolve().parents[1]
    repo = package.parent / "assets"
    return repo if repo.exists() else package / "assets"


# ----------------------------------------------------------------------------------------
# The simulated person

@dataclass(frozen=True)
class HumanArm:
    """The simulated person's treated arm (a typical adult).

    Lengths in m, masses in kg; ``passive_*`` and ``muscle_*`` per joint in the order
    [AR, PE, SE] (Nm/rad, Nms/rad). The elbow frame (where the brace ties the arm to the
    flange) lies ``brace_offset_m`` beyond the elbow along the humerus, so the estimator's
    L is ``upper_arm_m + brace_offset_m``. ``gh_offset_m``: displacement of the true GH
    centre from where the placement puts it (shoulder frame): the estimator does not know it.
    Segment data after Winter (upper arm COM at 0.436 of its length; forearm and hand COM
    0.682 of the elbow-wrist length from the elbow).
    """

    upper_arm_m: float = 0.31
    brace_offset_m: float = 0.03
    forearm_m: float = 0.27
    upper_arm_kg: float = 2.0
    forearm_hand_kg: float = 1.5
    upper_arm_com: float = 0.436
    forearm_com: float = 0.682
    passive_stiffness: tuple = (0.5, 1.0, 1.0)
    passive_damping: tuple = (0.3, 0.5, 0.5)
    rest_deg: tuple = (0.0, 20.0, 30.0)
    muscle_kp: tuple = (20.0, 60.0, 60.0)
    muscle_kd: tuple = (2.0, 6.0, 6.0)
    gh_offset_m: tuple = (0.0, 0.0, 0.0)

    @classmethod
    def with_elbow_distance(cls, L=UPPER_ARM_M, **kw):
        """An arm whose elbow frame is L from the GH centre (upper arm L - brace offset)."""
        b = kw.pop("brace_offset_m", cls.brace_offset_m)
        return cls(upper_arm_m=L - b, brace_offset_m=b, **kw)

    @property
    def elbow_distance_m(self):
        return self.upper_arm_m + self.brace_offset_m

    def segments(self):
        """[(mass, COM in the humerus frame)] for the upper arm and the forearm + hand."""
        return [(self.upper_arm_kg, np.array([0.0, -self.upper_arm_com * self.upper_arm_m, 0.0])),
                (self.forearm_hand_kg, np.array([self.forearm_com * self.forearm_m, -self.upper_arm_m, 0.0]))]


#: Link indices of the human model: GH joints (PE, SE, AR), then the fixed elbow.
_H_PE, _H_SE, _H_AR, _H_FOREARM = 0, 1, 2, 3
_SKIN = "0.93 0.76 0.62 1"
_SHIRT = "0.25 0.42 0.65 1"
_BRACE = "0.15 0.15 0.17 1"
_PAD = "0.3 0.7 0.9 1"


def _v(geom, xyz, rpy, colour):
    return (f'    <visual><origin xyz="{xyz}" rpy="{rpy}"/><geometry>{geom}</geometry>'
            f'<material name="c{colour.replace(" ", "_").replace(".", "")}"><color rgba="{colour}"/>'
            '</material></visual>\n')


def human_urdf_text(side="left", arm=HumanArm()):
    """URDF of the seated person with the treated ``side`` arm in the brace.

    The base link (fixed) is the thorax; its frame is the shoulder frame of DESIGN.md
    section 1 at the treated arm's GH centre (x anterior, y up, z to the subject's right).
    Three revolute joints in the ISB order (right arm: PE about +y, SE about -x, AR about +y;
    left arm mirrored: -y, +x, -y) so that the joint values are [PE, SE, AR] in radians;
    then the humerus, and the forearm + hand (elbow fixed at 90 deg flexion, forearm along
    the humerus frame's +x) carrying the brace. No collision shapes; no joint damping here
    (the world applies the passive torques itself).
    """
    if side not in ("left", "right"):
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")
    s = 1.0 if side == "right" else -1.0
    med = -s * 0.18  # z of the body's mid-line: medial of the treated shoulder
    lu, b, lf = arm.upper_arm_m, arm.brace_offset_m, arm.forearm_m
    half_pi = f"{math.pi / 2:.9f}"
    thorax = (
        _v('<box size="0.22 0.50 0.30"/>', f"0 -0.23 {med:g}", "0 0 0", _SHIRT)
        + _v('<sphere radius="0.06"/>', "0 0 0", "0 0 0", _SHIRT)
        + _v('<sphere radius="0.06"/>', f"0 0 {2 * med:g}", "0 0 0", _SHIRT)
        + _v(f'<cylinder radius="0.06" length="{abs(2 * med):g}"/>', f"0 0 {med:g}", "0 0 0", _SHIRT)
        + _v('<cylinder radius="0.05" length="0.12"/>', f"0 0.08 {med:g}", f"{half_pi} 0 0", _SKIN)
        + _v('<sphere radius="0.11"/>', f"0.01 0.24 {med:g}", "0 0 0", _SKIN)
        # the other arm, hanging, and the thighs of a seated person
        + _v('<capsule radius="0.045" length="0.5"/>', f"0 -0.3 {2 * med:g}", f"{half_pi} 0 0", _SHIRT)
        + _v('<box size="0.45 0.14 0.32"/>', f"0.18 -0.55 {med:g}", "0 0 0", "0.2 0.2 0.3 1")
    )
    upper = (_v(f'<capsule radius="0.045" length="{lu - 0.04:g}"/>', f"0 {-lu / 2:g} 0", f"{half_pi} 0 0", _SKIN))
    forearm = (
        _v(f'<capsule radius="0.035" length="{lf - 0.02:g}"/>', f"{lf / 2:g} 0 0", f"0 {half_pi} 0", _SKIN)
        + _v('<box size="0.09 0.03 0.08"/>', f"{lf + 0.05:g} 0 0", "0 0 0", _SKIN)
        # the brace: a padded trough under the forearm and a plate under the elbow
        + _v(f'<box size="{lf:g} 0.012 0.09"/>', f"{lf / 2:g} -0.045 0", "0 0 0", _PAD)
        + _v('<cylinder radius="0.055" length="0.012"/>', f"0 {-b + 0.006:g} 0", f"{half_pi} 0 0", _BRACE)
        + _v(f'<box size="0.05 {b:g} 0.05"/>', f"0 {-b / 2:g} 0", "0 0 0", _BRACE)
    )
    (m_u, c_u), (m_f, c_f) = arm.segments()
    c_f_local = c_f - np.array([0.0, -lu, 0.0])
    Iu_t, Iu_l = m_u * (0.322 * lu) ** 2, m_u * (0.1 * lu) ** 2
    If_t, If_l = m_f * (0.468 * lf) ** 2, m_f * (0.12 * lf) ** 2

    def link(name, mass, com, I, visuals=""):
        return (f'  <link name="{name}">\n    <inertial><origin xyz="{com[0]:g} {com[1]:g} {com[2]:g}"/>'
                f'<mass value="{mass:g}"/><inertia ixx="{I[0]:g}" ixy="0" ixz="0" iyy="{I[1]:g}" iyz="0" '
                f'izz="{I[2]:g}"/></inertial>\n{visuals}  </link>')

    def joint(name, parent, child, axis, xyz="0 0 0", lower=None, upper=None):
        kind = "fixed" if axis is None else "revolute"
        txt = (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/><child link="{child}"/>\n'
               f'    <origin xyz="{xyz}" rpy="0 0 0"/>\n')
        if axis is not None:
            txt += (f'    <axis xyz="{axis[0]:g} {axis[1]:g} {axis[2]:g}"/>\n'
                    f'    <limit lower="{math.radians(lower):.6f}" upper="{math.radians(upper):.6f}" '
                    'effort="200" velocity="10"/>\n'
                    f'    <dynamics damping="0" friction="0"/>\n')
        return txt + "  </joint>"

    tiny = (1e-4, 1e-4, 1e-4)
    parts = [
        '<?xml version="1.0"?>',
        f'<!-- Simulated person, {side} arm in the brace (generated by human_urdf_text, bullet_therapy/sim/).',
        '     Joint values = ground-truth shoulder state: gh_pe = PE, gh_se = SE, gh_ar = AR (rad).',
        f'     Upper arm {lu:g} m, elbow frame {lu + b:g} m from the GH centre; {m_u:g} kg upper arm,',
        f'     {m_f:g} kg forearm and hand. -->',
        f'<robot name="human_{side}">',
        link("thorax", 30.0, (0.0, -0.23, med), (1.0, 1.0, 1.0), thorax),
        link("gh_pe_link", 0.05, (0, 0, 0), tiny),
        link("gh_se_link", 0.05, (0, 0, 0), tiny),
        link("humerus", m_u, c_u, (Iu_t, Iu_l, Iu_t), upper),
        link("forearm_hand", m_f, c_f_local, (If_l, If_t, If_t), forearm),
        # joint limits a little beyond the anatomical ranges; they never touch in a task
        joint("gh_pe", "thorax", "gh_pe_link", (0, s, 0), lower=-60, upper=180),
        joint("gh_se", "gh_pe_link", "gh_se_link", (-s, 0, 0), lower=-30, upper=170),
        joint("gh_ar", "gh_se_link", "humerus", (0, s, 0), lower=-120, upper=120),
        joint("elbow", "humerus", "forearm_hand", None, xyz=f"0 {-lu:g} 0"),
        "</robot>\n",
    ]
    return "\n".join(parts)


def write_human_urdfs(directory=None, arm=HumanArm()):
    """Write ``human_left.urdf`` and ``human_right.urdf`` (the default arm) into
    ``directory`` (default: ``assets/urdf``). Returns the paths."""
    d = Path(directory) if directory is not None else assets_dir() / "urdf"
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for side in ("left", "right"):
        path = d / f"human_{side}.urdf"
        path.write_text(human_urdf_text(side, arm))
        out.append(path)
    return out


# ----------------------------------------------------------------------------------------
# Controller parameters

@dataclass(frozen=True)
class ControllerParams:
    """Gains and rates of the impedance controller.

    ``damping``: ``"unit_mass"`` for the paper's D = 2 sqrt(K), or ``"ratio"`` for damping
    ratio ``zeta`` on the robot's task-space inertia. ``nullspace_stiffness`` P_N (Nm/rad);
    D_N = 2 sqrt(P_N) unless ``nullspace_damping`` is given. ``slow_period`` steps between
    updates of the slowly varying terms (Jacobian, null-space projector, task-space inertia,
    damping, the robot's gravity torques and the arm's gravity load) and of the mapping of
    the shoulder-space reference to the flange (in between, the reference pose moves on with
    its exact twist); ``human_period`` between updates of the person's joint torques;
    ``ik_period`` between updates of the null-space reference posture (multiples of
    ``slow_period``). ``arm_feedforward``:
    add the nominal arm's gravity load on the brace (from the estimated state) in therapy
    and hold; ``arm_feedforward_compliant`` also in compliant mode (off: in the functionality
    test the person carries their own arm).
    """

    k_translation: float = 400.0
    k_rotation: float = 20.0
    damping: str = "unit_mass"
    zeta: float = 1.0
    nullspace_stiffness: float = 10.0
    nullspace_damping: float = None
    slow_period: int = 40
    human_period: int = 10
    ik_period: int = 40
    arm_feedforward: bool = True
    arm_feedforward_compliant: bool = False
    pose: str = "taylor"
    velocity_limit_fraction: float = 0.8
    velocity_limit_gain: float = 20.0


def _quat_from_matrix(R):
    """Quaternion [x, y, z, w] of a rotation matrix (array or nested lists)."""
    if isinstance(R, np.ndarray):
        R = R.tolist()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    t = r00 + r11 + r22
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        return [(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s]
    d = [r00, r11, r22]
    i = d.index(max(d))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + R[i][i] - R[j][j] - R[k][k]) * 2
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (R[j][i] + R[i][j]) / s
    q[k] = (R[k][i] + R[i][k]) / s
    q[3] = (R[k][j] - R[j][k]) / s
    return q


def _rotvec(R):
    """Rotation vector of a rotation matrix given as 9 floats (row-major); scalar math,
    valid for angles well below pi (the controller's errors)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    c = (r00 + r11 + r22 - 1.0) * 0.5
    c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
    a = math.acos(c)
    s = math.sin(a)
    f = 0.5 if a < 1e-6 else a / (2.0 * s) if s > 1e-9 else 0.5
    return (f * (r21 - r12), f * (r02 - r20), f * (r10 - r01))


# ----------------------------------------------------------------------------------------

#: Steps whose torques are kept for the torque-rate statistics before they are summed.
_TAU_BLOCK = 400
_JOINT_LIMITS = tuple(iiwa.JOINT_LIMITS.tolist())
_VELOCITY_LIMITS = tuple(iiwa.VELOCITY_LIMITS.tolist())
_TORQUE_LIMITS = tuple(iiwa.TORQUE_LIMITS_NM.tolist())


_EYE7 = np.eye(7)
_DAMP6 = 1e-8 * np.eye(6)

class TherapyWorld:
    """The robot, the person and the brace in one PyBullet world, stepped at 1 kHz.

    Parameters
    ----------
    side : "left" | "right"
        The treated arm.
    placement : Placement or None
        Where the person sits relative to the robot; None: ``Placement.default(side)``.
    tie : BraceTie
        The brace's tie between the flange and the elbow frame (and its mounting angle).
    upper_arm_m : float
        L, GH centre to the elbow frame, as the robot assumes it (reference mapping and
        estimator). The simulated arm is ``human`` (default: an arm with the same L).
    gui : bool
        Open PyBullet's own window (pacing is the caller's job).
    seed : int
        Seed of the IK restarts.
    human : HumanArm or None
        The simulated person's arm (true geometry, passive properties, muscles, GH offset).
    controller : ControllerParams or None
    encoder_noise_deg : float
        Standard deviation (deg) of Gaussian noise on every joint angle the robot *reads* for
        estimation and calibration (:meth:`estimate`, :meth:`calibrate_shoulder`), drawn anew
        at each reading from ``noise_seed``. The 1 kHz control loop reads the clean values: at
        400 N/m a sub-millimetre jitter is a fraction of a newton, and drawing noise every 1 ms
        would cost the step. Off (0) by default.
    noise_seed : int
    true_tie : BraceTie or None
        The brace as it is really clamped (the simulation's constraint), when it differs from
        ``tie``, the robot's assumption (e.g. a mounting angle a few degrees off); None: ``tie``.
    gh_motion : callable or None
        Simulation of a GH centre that moves with the arm: ``gh_motion(alpha_true_deg) ->
        (3,)`` m, shoulder frame, added to ``human.gh_offset_m``. The thorax (the fixed base
        of the person) is moved kinematically to it every 10 ms.
    """

    def __init__(self, side="left", placement=None, tie=BraceTie(), upper_arm_m=UPPER_ARM_M,
                 gui=False, seed=0, human=None, controller=None, start_deg=(0.0, 0.0, 90.0), panels=False,
                 profile=False, solver="dantzig", solver_iterations=10, renderer="tiny",
                 encoder_noise_deg=0.0, noise_seed=0, true_tie=None, gh_motion=None):
        if side not in ("left", "right"):
            raise ValueError(f"side: expected 'left' or 'right', got {side!r}")
        self.side = side
        self.placement = Placement.default(side) if placement is None else placement
        self.tie = tie
        self.true_tie = tie if true_tie is None else true_tie
        self.L = float(upper_arm_m)
        if not (encoder_noise_deg >= 0 and math.isfinite(encoder_noise_deg)):
            raise ValueError(f"encoder_noise_deg: must be >= 0 and finite, got {encoder_noise_deg!r}")
        self.encoder_noise_deg = float(encoder_noise_deg)
        self._noise_rad = math.radians(self.encoder_noise_deg)
        self._rng = np.random.default_rng(noise_seed)
        self._gh_motion = gh_motion
        self.gh_fit = None              # the last accepted calibration: (GHFit, motion s)
        self.human = HumanArm.with_elbow_distance(self.L) if human is None else human
        self.params = ControllerParams() if controller is None else controller
        self.seed = int(seed)
        self.gui = bool(gui)
        self._tmpdir = None
        self._mode = "therapy"
        self._closed = False

        # PyBullet's window announces its threads, its OpenGL vendor and its shutdown on stdout,
        # from its own thread, at any time: its C-level stdout goes to stderr for good, and
        # Python's stdout keeps the real one, so the CLI's stdout stays its one line.
        if gui:
            _move_c_stdout_to_stderr()
        with _Silenced():
            self.cid = p.connect(p.GUI if gui else p.DIRECT)
        if self.cid < 0:
            raise RuntimeError("could not start PyBullet (no display for the GUI?)")
        c = self.cid
        if renderer not in RENDERERS:
            raise ValueError(f"renderer: expected one of {', '.join(RENDERERS)}, got {renderer!r}")
        self._gl = None if gui or renderer == "tiny" else _load_egl(c, keep_software=renderer == "egl")
        p.setTimeStep(DT, physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        # The brace's fixed constraint is most of the physics' cost. The MLCP (Dantzig)
        # solver keeps it rigid to ~1e-4 mm / 1e-5 deg and costs less than the default
        # iterative solver; it announces itself on stdout, hence the silencing (and one
        # silenced step below).
        with _Silenced():
            p.setPhysicsEngineParameter(numSolverIterations=int(solver_iterations), physicsClientId=c)
            if solver == "dantzig":
                p.setPhysicsEngineParameter(constraintSolverType=p.CONSTRAINT_SOLVER_LCP_DANTZIG,
                                            physicsClientId=c)
        self._trail_last = None
        self._st = None
        if gui:
            # the window's own panels only when asked for; the camera on the person and the robot
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 1 if panels else 0, physicsClientId=c)
            p.resetDebugVisualizerCamera(1.5, 150, -22, list(self.placement.p * 0.5 + [0, 0, 0.1]),
                                         physicsClientId=c)

        urdf_dir = assets_dir() / "urdf"
        self.robot = p.loadURDF(str(urdf_dir / "iiwa7.urdf"), [0, 0, 0], [0, 0, 0, 1], useFixedBase=True,
                                flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        # The human: static file for the default arm, else a generated one.
        text = human_urdf_text(side, self.human)
        static = urdf_dir / f"human_{side}.urdf"
        if static.exists() and static.read_text() == text:
            hpath = static
        else:
            self._tmpdir = tempfile.TemporaryDirectory(prefix="bullet_therapy_")
            hpath = Path(self._tmpdir.name) / f"human_{side}.urdf"
            hpath.write_text(text)
        R_pl = self.placement.R
        self._gh_placed = self.placement.p + R_pl @ np.asarray(self.human.gh_offset_m, dtype=float)
        self._gh_true = self._gh_placed.copy()
        self._body_quat = _quat_from_matrix(R_pl)
        self.body = p.loadURDF(str(hpath), list(self._gh_true), self._body_quat, useFixedBase=True,
                               flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        # PyBullet places a base by its centre of mass, not by its link frame (the GH centre)
        self._base_com = np.array(p.getBasePositionAndOrientation(self.body, physicsClientId=c)[0]) - self._gh_true

        self._rj = list(range(7))
        self._hj = [_H_PE, _H_SE, _H_AR]
        self._facing_true = self.placement.facing_deg
        self._R_pl_true = R_pl
        # default velocity motors off: torque control only (robot and human)
        p.setJointMotorControlArray(self.robot, self._rj, p.VELOCITY_CONTROL, forces=[0.0] * 7, physicsClientId=c)
        p.setJointMotorControlArray(self.body, self._hj, p.VELOCITY_CONTROL, forces=[0.0] * 3, physicsClientId=c)
        # no velocity drag on any link: the only damping is what the models say
        for body, n in ((self.robot, 8), (self.body, 4)):
            for j in range(-1, n):
                p.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)

        # constant controller pieces
        self._K = stiffness(self.params.k_translation, self.params.k_rotation)
        self._Kd = np.diag(self._K).copy()
        self._PN = self.params.nullspace_stiffness
        self._DN = (2.0 * math.sqrt(self._PN) if self.params.nullspace_damping is None
                    else self.params.nullspace_damping)
        self._hk = np.array(self.human.passive_stiffness, float)[[1, 2, 0]]  # joint order PE, SE, AR
        self._hc = np.array(self.human.passive_damping, float)[[1, 2, 0]]
        self._hrest = np.radians(np.array(self.human.rest_deg, float)[[1, 2, 0]])
        self._hkp = np.array(self.human.muscle_kp, float)[[1, 2, 0]]
        self._hkd = np.array(self.human.muscle_kd, float)[[1, 2, 0]]
        self._hk_l, self._hc_l, self._hrest_l = self._hk.tolist(), self._hc.tolist(), self._hrest.tolist()
        self._h_axes = [np.array(p.getJointInfo(self.body, j, physicsClientId=c)[13]) for j in self._hj]
        self._hkp_l, self._hkd_l = self._hkp.tolist(), self._hkd.tolist()
        self._vel_check = float(self.params.velocity_limit_fraction * iiwa.VELOCITY_LIMITS.min())
        self._slow_period = int(self.params.slow_period)
        self._human_period = int(self.params.human_period)
        self._human_phase = self._human_period // 2
        self._lim = iiwa.TORQUE_LIMITS_NM
        self._neg_lim = -iiwa.TORQUE_LIMITS_NM
        self._D_unit = damping_unit_mass(self._K)
        self._fl_com = list(iiwa.LINK_INERTIA[8][1])
        self._prof = [0.0, 0.0, 0.0, 0] if profile else None
        if self.params.pose not in ("taylor", "exact"):
            raise ValueError(f"controller.pose: expected 'taylor' or 'exact', got {self.params.pose!r}")
        self._taylor = self.params.pose == "taylor"
        self._set_arm_model()
        self._q_path_start = None
        self._path = None  # (dense states, joint path) of the last checked path
        self._path_idx = 0
        # cached frames: base <- shoulder rotation, GH centre, the tie
        self._R_pl = self.placement.R
        self._R_pl_T = self._R_pl.T.copy()
        self._gh = self.placement.p
        self._E = self.tie.ee_R_elbow
        self._E_T = self._E.T.copy()
        self._off = np.asarray(self.tie.offset_m, dtype=float)
        self._has_off = bool(np.any(self._off))

        # put everything at the start pose and tie the brace
        alpha0 = check_state(start_deg, what="start state")
        self._move_thorax(alpha0)
        q0 = self._solve(alpha0, nominal_first=True)
        self._reset_pose(alpha0, q0)
        self._tie_brace()
        with _Silenced():  # the solver's messages come with the first step
            p.stepSimulation(physicsClientId=c)
        self._reset_pose(alpha0, q0)
        self._init_state(alpha0, q0)

    # ------------------------------------------------------------------ building blocks
    def _solve(self, alpha, q_seed=None, nominal_first=False):
        """IK of the flange pose that puts the *true* arm at alpha.

        ``nominal_first``: seed it with the best restart of the pose the robot assumes (the
        nominal geometry), the very question `check_path` asks first of a path that starts
        at ``alpha``, so that a process solves its start pose once (the world's first
        posture only ties the brace: `settle` re-solves it from the checked path)."""
        if q_seed is None and self._q_path_start is not None:
            q_seed = self._q_path_start
        if q_seed is None and nominal_first:
            found = ik_restarts(*self.reference_flange_pose(alpha), seed=self.seed, store=DISK)
            q_seed = found[0][0] if found else None
        p_f, R_f = self._true_flange_pose(alpha)
        if q_seed is not None:
            q, err = iiwa.ik(p_f, R_f, q_seed, iters=300)
            if err < 1e-5:
                return q
        rng_best = None
        for k in range(3):
            sols = ik_restarts(p_f, R_f, seed=self.seed + k, store=DISK)
            if sols:
                rng_best = sols[0][0]
                break
        if rng_best is None:
            raise UnreachableError(
                f"unreachable state [AR, PE, SE] = {list(np.round(alpha, 1))} deg ({self.side} arm): "
                "no IK solution (out of the robot's reach)", index=0, state_deg=alpha)
        return rng_best

    def _true_flange_pose(self, alpha):
        """Flange pose (base frame) that puts the simulated arm at alpha (true geometry)."""
        pl = Placement(tuple(self._gh_true), self._facing_true)
        return flange_pose(alpha, self.side, pl, self.true_tie, self.human.elbow_distance_m)

    def _move_thorax(self, alpha_deg):
        """With ``gh_motion``: put the person's thorax (and so their true GH centre) where the
        model says it is at the true state ``alpha_deg``. A kinematic drive of the fixed base
        (PyBullet moves a fixed base only by a reset; the brace constraint then takes the arm
        and the robot along within a step)."""
        if self._gh_motion is None:
            return
        off = np.asarray(self._gh_motion(np.asarray(alpha_deg, dtype=float)), dtype=float).reshape(3)
        self._gh_true = self._gh_placed + self._R_pl_true @ off
        p.resetBasePositionAndOrientation(self.body, (self._gh_true + self._base_com).tolist(), self._body_quat,
                                          physicsClientId=self.cid)

    def _set_arm_model(self):
        """What the robot assumes about the arm's load: the nominal segments for its L."""
        self._arm_model = HumanArm.with_elbow_distance(self.L).segments()
        self._arm_masses = np.array([m for m, _ in self._arm_model])
        self._arm_coms = np.array([c_ for _, c_ in self._arm_model])

    def _joint_states(self):
        """The robot's joint states since the last physics step, read once: the estimator
        reads them after a step and the next step's control law and slow terms use the same."""
        st = self._st
        if st is None:
            st = self._st = p.getJointStates(self.robot, self._rj, physicsClientId=self.cid)
        return st

    def _read_encoders(self):
        """The joint angles (rad, 7 values) as the robot reads them for estimation and
        calibration: the simulator's, plus ``encoder_noise_deg`` of Gaussian noise."""
        q = [s_[0] for s_ in self._joint_states()]
        if self._noise_rad:
            return np.array(q) + self._rng.normal(0.0, self._noise_rad, 7)
        return q        # a list: the numpy FK reads it as floats, and the estimator runs at 100 Hz

    def _reset_pose(self, alpha, q):
        c = self.cid
        self._st = None
        for i in range(7):
            p.resetJointState(self.robot, i, float(q[i]), 0.0, physicsClientId=c)
        hq = np.radians([alpha[1], alpha[2], alpha[0]])
        for j, v in zip(self._hj, hq):
            p.resetJointState(self.body, j, float(v), 0.0, physicsClientId=c)

    def _tie_brace(self):
        """JOINT_FIXED constraint flange <-> forearm: the elbow frame is at the tie's offset
        and orientation in the flange frame, and on the humerus axis ``brace_offset`` beyond
        the elbow in the forearm link (constraint frames are relative to the links' centres
        of mass)."""
        c = self.cid
        fl_com = np.asarray(iiwa.LINK_INERTIA[8][1])
        (_, _), (_, c_f) = self.human.segments()
        lu = self.human.upper_arm_m
        c_f_local = c_f - np.array([0.0, -lu, 0.0])
        elbow_in_forearm = np.array([0.0, -self.human.brace_offset_m, 0.0])
        self.constraint = p.createConstraint(
            self.robot, iiwa.FLANGE_LINK, self.body, _H_FOREARM, p.JOINT_FIXED, [0, 0, 0],
            list(np.asarray(self.true_tie.offset_m, float) - fl_com), list(elbow_in_forearm - c_f_local),
            _quat_from_matrix(self.true_tie.ee_R_elbow), [0, 0, 0, 1], physicsClientId=c)
        p.changeConstraint(self.constraint, maxForce=5000.0, physicsClientId=c)

    def _init_state(self, alpha, q):
        self._push = None
        self._qd_last = [0.0] * 7
        self._t = 0.0
        self._k = 0
        self._q_r = np.array(q, float)
        self._alpha_ref = np.array(alpha, float)
        self._alpha_ref_vel = np.zeros(3)
        self._alpha_prev = np.array(alpha, float)
        self._tau = np.zeros(7)
        self._tau_h = [0.0, 0.0, 0.0]
        self._g_h = np.zeros(3)
        self._stats_reset()
        self._set_reference(alpha, np.zeros(3))
        self._set_human_damping()
        self._slow_update(full=True)

    def _stats_reset(self):
        self._n = 0
        self._tau_rate_sq = np.zeros(7)
        self._taus = []                    # the torques since the last flush, 7 a step, flat
        self._tau_prev = self._tau.tolist()
        self._min_margin = np.inf
        self._max_vel_ratio = 0.0
        self._n_saturated = 0

    def _robot_state(self):
        st = self._joint_states()
        return np.array([s[0] for s in st]), np.array([s[1] for s in st])

    # ------------------------------------------------------------------ reference mapping
    def reference_flange_pose(self, alpha_deg):
        """Flange pose (base frame) for a shoulder state, with the robot's assumptions
        (nominal GH centre from the placement, L = ``upper_arm_m``)."""
        return flange_pose(alpha_deg, self.side, self.placement, self.tie, self.L)

    def _set_reference(self, alpha, vel):
        """Reference pose and twist of the flange from a shoulder-space reference.

        The twist is exact: the humerus turns about the GH centre with the angular velocity
        of the ISB sequence (right arm ``w = y PE' - R_y(PE) x SE' + R y AR'``; the left arm
        its mirror image, ``w_left = -M w_right``), and the flange moves with it."""
        self._alpha_ref = a = np.asarray(alpha, float)
        self._alpha_ref_vel = da = np.asarray(vel, float)
        p_s, R_s = elbow_pose(a, self.side, self.L)
        Rb = self._R_pl
        R_e = Rb @ R_s
        R_r = R_e @ self._E_T
        p_e = self._gh + Rb @ p_s
        p_r = p_e - R_r @ self._off if self._has_off else p_e
        if da[0] or da[1] or da[2]:
            pe = math.radians(a[1])
            d = np.radians(da)
            sg = 1.0 if self.side == "right" else -1.0
            # right: [0,1,0] PE' - [cPE, 0, -sPE] SE' + R[:,1] AR'; left: the mirror image
            w_s = (sg * np.array([0.0, 1.0, 0.0]) * d[1]
                   - sg * np.array([math.cos(pe), 0.0, -sg * math.sin(pe)]) * d[2]
                   + sg * R_s[:, 1] * d[0])
            w_r = Rb @ w_s
            r = p_r - self._gh
            v_r = np.array([w_r[1] * r[2] - w_r[2] * r[1], w_r[2] * r[0] - w_r[0] * r[2],
                            w_r[0] * r[1] - w_r[1] * r[0]])
        else:
            v_r = np.zeros(3)
            w_r = np.zeros(3)
        self._p_r, self._R_r, self._v_r, self._w_r = p_r, R_r, v_r, w_r
        self._ref_lists()

    def _slow_update(self, full=False):
        """Update the slowly varying terms (every ``slow_period`` steps): Jacobian, null-space
        projector, damping, the robot's gravity torques and the arm's gravity load, folded
        into one affine map ``tau = G z + c`` of the fast signals ``z = [x_r - x;
        xdot_r - xdot; q; qdot]``, so that a 1 ms step costs one 7x26 matvec.

        The Jacobian, mass matrix and gravity torques come from PyBullet's functions
        evaluated on the robot's URDF at the encoder values (the robot's own model: they
        equal :mod:`bullet_therapy.iiwa` to 1e-14 and cost a fifth of the numpy Jacobian);
        the estimator uses the numpy FK."""
        c = self.cid
        ql = [s_[0] for s_ in self._joint_states()]
        z7 = [0.0] * 7
        jl, ja = p.calculateJacobian(self.robot, iiwa.FLANGE_LINK, self._fl_com, ql, z7, z7, physicsClientId=c)
        J = np.array(jl + ja)
        ls = p.getLinkState(self.robot, iiwa.FLANGE_LINK, 0, 1, physicsClientId=c)
        p_f = np.array(ls[4])
        R_f = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        self._J = J
        self._Jv = J[:3]          # the flange's linear velocity is J_v qd (safety_readings)
        JT = J.T
        # N = I - J^T J^{+T} with J^+ = J^T (J J^T)^-1 (full row rank; slightly damped)
        N = _EYE7 - JT @ iiwa.solve(J @ JT + _DAMP6, J)
        self._N = N
        compliant = self._mode == "compliant"
        if compliant:
            Kd = np.zeros(6)
            Dm = np.zeros((6, 6))
            PN = 0.0
        else:
            Kd = self._Kd
            PN = self._PN
            if self.params.damping == "ratio":
                M = np.array(p.calculateMassMatrix(self.robot, ql, physicsClientId=c))
                Dm = damping_from_ratio(task_inertia(J, M), self._K, self.params.zeta)
            else:
                Dm = self._D_unit
        self._Dm = Dm
        self._g = np.array(p.calculateInverseDynamics(self.robot, ql, z7, z7, physicsClientId=c))
        ff = self.params.arm_feedforward if not compliant else self.params.arm_feedforward_compliant
        if ff:
            self._tau_ff = self._arm_load_torques(J, p_f, R_f)
        else:
            self._tau_ff = np.zeros(7)
        # compliant (paper Sec. III-C): every impedance parameter 0, the null-space damping too
        DN = 0.0 if compliant else self._DN
        self._JTK = JT * Kd
        self._JTD = JT @ Dm
        self._c_base = (PN * (N @ self._q_r) if PN else 0.0) + self._g + self._tau_ff
        if not self._taylor:
            # z = [x (3); rotation error (3); v (3); w (3); q (7); qd (7); t - t_r]
            G = np.empty((7, 27))
            G[:, 0:3] = -JT[:, :3] * Kd[:3]
            G[:, 3:6] = JT[:, 3:] * Kd[3:]
            G[:, 6:12] = -JT @ Dm
            G[:, 12:19] = -PN * N
            G[:, 19:26] = -DN * N
            self._G = G
            self._fold_reference()
            if full:
                self._human_update()
            return
        # The first-order (Taylor) form of the same law about the encoder values q0 of this
        # update: x(q) = x0 + J (q - q0), rotation error e_R(q) = e_R0 - J_w (q - q0),
        # xdot = J qd, so tau = G_t [q; qd; t - t0] + c_t. Between updates (40 ms, < 0.2 deg
        # of joint motion at therapy speeds) it differs from the exact law by O(dq^2).
        q0 = np.array(ql)
        self._q0 = q0
        dt_r = self._t - self._t_r
        twist = np.concatenate([self._v_r, self._w_r])
        e0 = np.empty(6)
        e0[:3] = self._p_r + self._v_r * dt_r - p_f
        e0[3:] = np.array(_rotvec((self._R_r @ R_f.T).ravel().tolist())) + self._w_r * dt_r
        JTK, JTD = self._JTK, self._JTD
        Gt = np.empty((7, 15))
        Gt[:, :7] = -JTK @ J - PN * N
        Gt[:, 7:14] = -JTD @ J - DN * N
        Gt[:, 14] = JTK @ twist
        self._Gt = Gt
        self._ct = JTK @ (e0 + J @ q0) + JTD @ twist + self._c_base
        self._t0 = self._t
        if full:
            self._human_update()

    def _human_update(self):
        """The person's joint torques, updated every ``human_period`` steps (a 10 ms
        zero-order hold, faster than human motor feedback): passive stiffness towards the
        rest posture, and in compliant mode the muscles: PD towards the scripted path plus
        their own gravity compensation. Passive (and muscle) damping is PyBullet's joint
        damping, applied every step."""
        c = self.cid
        hst = p.getJointStates(self.body, self._hj, physicsClientId=c)
        hq = [s_[0] for s_ in hst]
        if self._gh_motion is not None:
            self._move_thorax([math.degrees(hq[2]), math.degrees(hq[0]), math.degrees(hq[1])])
        hk, hr = self._hk_l, self._hrest_l
        tau_h = [-hk[i] * (hq[i] - hr[i]) for i in range(3)]
        if self._mode == "compliant":
            a = self._alpha_ref
            av = self._alpha_ref_vel
            ref = (math.radians(a[1]), math.radians(a[2]), math.radians(a[0]))
            vref = (math.radians(av[1]), math.radians(av[2]), math.radians(av[0]))
            g_h = self._human_gravity()
            kp, kd = self._hkp_l, self._hkd_l
            tau_h = [tau_h[i] + kp[i] * (ref[i] - hq[i]) + kd[i] * vref[i] + g_h[i] for i in range(3)]
        self._tau_h = tau_h

    def _human_gravity(self):
        """Joint torques that hold the arm against gravity, from its links' world poses.

        (Not ``p.calculateInverseDynamics``: for a fixed base it ignores the base's
        orientation, and the thorax is turned to face the robot.) All three GH joints pass
        through the GH centre and carry the whole arm, so tau_i = -a_i . sum m (c - gh) x g."""
        c = self.cid
        ls = p.getLinkStates(self.body, [_H_PE, _H_SE, _H_AR, _H_FOREARM], computeForwardKinematics=1,
                             physicsClientId=c)
        gh = np.array(ls[0][4])
        T = np.zeros(3)
        for li, m in ((2, self.human.upper_arm_kg), (3, self.human.forearm_hand_kg)):
            r = np.array(ls[li][0]) - gh
            T += m * np.array([r[1] * -9.81, -r[0] * -9.81, 0.0])  # r x (0, 0, -9.81) m
        frames = [self._R_pl,
                  np.array(p.getMatrixFromQuaternion(ls[0][5])).reshape(3, 3),
                  np.array(p.getMatrixFromQuaternion(ls[1][5])).reshape(3, 3)]
        return [float(-(R @ a) @ T) for R, a in zip(frames, self._h_axes)]

    def _set_human_damping(self):
        damp = self._hc + (self._hkd if self._mode == "compliant" else 0.0)
        for j, d in zip(self._hj, damp):
            p.changeDynamics(self.body, j, jointDamping=float(d), physicsClientId=self.cid)

    def _arm_load_torques(self, J, p_f, R_f):
        """Joint torques that carry the nominal arm's weight through the brace, at the
        measured flange pose (the arm's gravity load, about 20 N at the start pose)."""
        p_e = p_f + R_f @ self._off if self._has_off else p_f
        R_e = R_f @ self._E
        gh = self._gh
        # the humerus frame at the GH centre has the elbow frame's orientation; its origin is
        # the GH centre, which the robot assumes where the placement puts it
        coms = gh + self._arm_coms @ R_e.T
        f, m = arm_support_wrench(gh, p_e, coms, self._arm_masses)
        r = p_e - p_f
        m_fl = m + np.array([r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]])
        return J.T @ np.concatenate([f, m_fl])

    def _update_q_r(self):
        """Null-space reference posture. Along a checked path: the joint path that
        :meth:`check_path` validated (with its margins), interpolated at the reference, so
        the robot stays on that branch. Elsewhere: a few IK iterations from the last q_r
        towards the reference flange pose, with a gentle push away from the joint limits."""
        if self._path is not None and self._mode == "therapy":
            A, Q = self._path
            i0 = self._path_idx
            lo, hi = max(0, i0 - 5), min(len(A), i0 + 60)
            d = np.max(np.abs(A[lo:hi] - self._alpha_ref), axis=1)
            j = int(np.argmin(d)) + lo
            if d[j - lo] < 2.0:
                self._path_idx = j
                # interpolate towards the neighbour on the side of the reference
                best = Q[j]
                for n in (j - 1, j + 1):
                    if 0 <= n < len(A):
                        seg = A[n] - A[j]
                        L2 = float(seg @ seg)
                        if L2 > 0:
                            u = float((self._alpha_ref - A[j]) @ seg) / L2
                            if 0.0 < u <= 1.0:
                                best = Q[j] + u * (Q[n] - Q[j])
                                break
                self._q_r = best
                return
        self._q_r, _ = iiwa.ik(self._p_r, self._R_r, self._q_r, iters=3, nullspace_steps=1,
                               nullspace_max_step=0.004)

    # ------------------------------------------------------------------ public API
    def check_path(self, alpha_path_deg, margin_deg=MARGIN_DEG):
        """Check a whole task path (M, 3) for reachability with IK before anything moves.

        Raises UnreachableError (a ValueError) naming the first unreachable state. Returns
        the joint path (K, 7) rad; its start is used by the next :meth:`settle`."""
        qs = _check_path(alpha_path_deg, self.side, self.placement, self.tie, self.L,
                         margin_deg=margin_deg, store=DISK)
        dense, _ = densify(np.atleast_2d(np.asarray(alpha_path_deg, dtype=float)))
        self._q_path_start = qs[0]
        self._path = (dense, qs)
        self._path_idx = 0
        return qs

    def settle(self, alpha_deg, duration_s=1.0):
        """Put robot and arm at ``alpha`` (robot IK, arm joints, zero velocities) and let the
        world settle for ``duration_s`` under the current mode's control with a still
        reference. Resets the step statistics; not logged."""
        alpha = check_state(alpha_deg, what="settle state")
        self._move_thorax(alpha)
        q = self._solve(alpha)
        self._path_idx = 0
        self._reset_pose(alpha, q)
        self._init_state(alpha, q)
        if self._mode == "hold":
            self._hold_here()
        for _ in range(int(round(duration_s / DT))):
            self.step(alpha, (0.0, 0.0, 0.0))
        self._stats_reset()

    def set_mode(self, mode):
        """``"therapy"`` | ``"compliant"`` | ``"hold"``."""
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
        self._mode = mode
        if mode == "hold":
            self._hold_here()
        elif mode == "compliant":
            # the person's own path starts where the arm is
            self._alpha_ref = self.ground_truth()
            self._alpha_ref_vel = np.zeros(3)
        else:
            self._set_reference(self._alpha_ref, np.zeros(3))
        self._set_human_damping()
        self._slow_update(full=True)

    @property
    def mode(self):
        return self._mode

    @property
    def gh_center_m(self):
        """The GH centre the estimate assumes, robot base frame (m)."""
        return np.array(self._gh, dtype=float)

    @property
    def gh_calibration(self):
        """The session metadata's ``gh_calibration`` (DESIGN.md section 3): ``{center_m,
        residual_mm, method, motion_s}`` of the last accepted calibration, or None."""
        return None if self.gh_fit is None else self.gh_fit[0].to_metadata(self.gh_fit[1])

    @property
    def gh_offset_mm(self):
        """The simulated person's true GH offset from the centre the placement assumes
        (anterior, superior, lateral; mm: lateral is -z of the shoulder frame for the left arm,
        +z for the right), or None when there is none. A calibration does not change it."""
        off = np.asarray(self.human.gh_offset_m, dtype=float)
        return None if not np.any(off) else 1000.0 * shoulder_frame_to_asl(off, self.side)

    def set_gh_center(self, center_m, upper_arm_m=None):
        """Use ``center_m`` (robot base frame, m) as the GH centre from now on, everywhere the
        robot assumes one: the estimator, the reference mapping (shoulder state -> flange pose),
        the arm-load feed-forward, the next :meth:`check_path` (so the reachability check must
        run again: the joint path checked before is dropped), the camera and `gh_center_m`.
        The simulated person's true centre does not move.

        ``upper_arm_m``: also replace L, the GH-centre-to-elbow-frame distance of the reference
        mapping and the arm-load model. A calibration passes the distance it measured (the
        fitted centre in the flange frame, less the tie's offset): with the nominal L the
        reference puts the flange off the sphere the real elbow moves on, and the impedance
        presses the arm along the humerus (400 N/m x 2 cm = 8 N) for nothing. The estimate does
        not depend on L (it uses the direction from the centre to the elbow). None keeps L.
        """
        c = np.asarray(center_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(c)):
            raise ValueError(f"set_gh_center: centre must be finite, got {c.tolist()}")
        if upper_arm_m is not None:
            if not (math.isfinite(upper_arm_m) and upper_arm_m > 0):
                raise ValueError(f"set_gh_center: upper_arm_m must be positive, got {upper_arm_m!r}")
            self.L = float(upper_arm_m)
            self._set_arm_model()
        self.placement = Placement(tuple(float(v) for v in c), self.placement.facing_deg)
        self._gh = c.copy()
        self._q_path_start = None
        self._path = None
        self._path_idx = 0
        if self._mode == "therapy":
            self._set_reference(self._alpha_ref, self._alpha_ref_vel)
        self._slow_update()

    def calibration(self, start_deg=(0.0, 0.0, 90.0), rom_deg=None, amplitude_deg=AMPLITUDE_DEG,
                    speed_deg_s=CALIBRATION_SPEED_DEG_S, t_s=0.01):
        """Begin a shoulder calibration (:class:`ShoulderCalibration`): for a driver that runs
        it piece by piece (the GUI, paced by the wall clock). :meth:`calibrate_shoulder` runs
        one to the end."""
        return ShoulderCalibration(self, start_deg, rom_deg, amplitude_deg, speed_deg_s, t_s)

    def calibrate_shoulder(self, start_deg=(0.0, 0.0, 90.0), rom_deg=None, amplitude_deg=AMPLITUDE_DEG,
                           speed_deg_s=CALIBRATION_SPEED_DEG_S, t_s=0.01, check=True, on_sample=None,
                           progress=None):
        """Fit the patient's GH centre with a slow robot motion about ``start_deg``, and use it.

        In therapy mode the robot moves the braced arm along
        :func:`bullet_therapy.gh_calibration.calibration_waypoints` (within ``rom_deg``,
        ``((lo, hi),) * 3`` for [AR, PE, SE], default the anatomical ranges), checked for
        reachability first (if the motion of ``amplitude_deg`` is not reachable, one of
        10 deg is tried); every ``t_s`` it records the flange pose from its own encoders
        (with their noise) through its own forward kinematics. The SCoRE fit
        (:func:`bullet_therapy.gh_calibration.score_fit`) needs neither the upper-arm length
        nor the brace offset. With ``check``, :func:`check_calibration` refuses inconsistent
        data (:class:`CalibrationError`; the centre is then left as it was). An accepted fit
        goes to :meth:`set_gh_center` with the fitted distance as L. Either way the arm is
        settled back at the start pose (not logged: nothing is) in the mode it was in.

        ``on_sample(calibration)`` is called every sample (a driver's safety monitor may raise
        from it to abort); ``progress(fraction)`` now and then. Returns ``(fit, motion_s)``.
        """
        cal = self.calibration(start_deg, rom_deg, amplitude_deg, speed_deg_s, t_s)
        try:
            n = 0
            while not cal.done:
                cal.advance(1)
                n += 1
                if on_sample is not None:
                    on_sample(cal)
                if progress is not None and n % 100 == 0:
                    progress(cal.progress)
        except BaseException:
            cal.abort()
            raise
        return cal.finish(check=check)

    def _hold_here(self):
        q, _ = self._robot_state()
        self._p_r, self._R_r = iiwa.fk(q)
        self._v_r = np.zeros(3)
        self._w_r = np.zeros(3)
        self._ref_lists()
        if hasattr(self, "_JTK"):
            self._slow_update()

    def _ref_lists(self):
        self._qr_quat = _quat_from_matrix(self._R_r.tolist())
        self._t_r = self._t
        if hasattr(self, "_G") and not self._taylor:
            self._fold_reference()

    def _fold_reference(self):
        """Fold the reference pose and twist into the affine map: ``c = c_base +
        J^T (K [p_r; 0] + D [v_r; w_r])`` and the last column of G, ``J^T K [v_r; w_r]``,
        multiplies the time since the reference was mapped."""
        twist = np.concatenate([self._v_r, self._w_r])
        self._G[:, 26] = self._JTK @ twist
        self._c = self._c_base + self._JTK[:, :3] @ self._p_r + self._JTD @ twist

    def step(self, alpha_ref_deg, alpha_ref_vel_deg_s=(0.0, 0.0, 0.0)):
        """Advance the world by one 1 ms step.

        Therapy: the robot's reference; compliant: the person's own scripted path (their
        muscles follow it; the robot only estimates); hold: ignored.

        The reference is mapped to the flange and the slowly varying terms are updated every
        ``slow_period`` steps (40 ms; see :meth:`_slow_update`); in between the reference
        pose moves on with its exact twist.
        """
        self.steps((alpha_ref_deg,), (alpha_ref_vel_deg_s,))

    def steps(self, alpha_refs_deg, alpha_ref_vels_deg_s):
        """One 1 ms `step` for each reference and its rate (two sequences of the same length),
        in order: the same steps, without a Python call and its look-ups every millisecond
        (the session loop runs its 10 ms sample like this)."""
        c, robot, rj, body, hj = self.cid, self.robot, self._rj, self.body, self._hj
        send, simulate, torque = p.setJointMotorControlArray, p.stepSimulation, p.TORQUE_CONTROL
        slow_period, human_period, human_phase = self._slow_period, self._human_period, self._human_phase
        vc, lim, neg_lim, taylor = self._vel_check, self._lim, self._neg_lim, self._taylor
        prof = self._prof
        for alpha_ref_deg, alpha_ref_vel_deg_s in zip(alpha_refs_deg, alpha_ref_vels_deg_s):
            k = self._k
            if prof is not None:
                t0 = _perf()
            # --- slow terms: every slow_period steps the reference mapping, the null-space
            # reference and the slowly varying terms; the person's torques in between
            if k % slow_period == 0:
                mode = self._mode
                if mode == "therapy":
                    self._set_reference(alpha_ref_deg, alpha_ref_vel_deg_s)
                elif mode == "compliant":
                    self._alpha_ref = np.asarray(alpha_ref_deg, float)
                    self._alpha_ref_vel = np.asarray(alpha_ref_vel_deg_s, float)
                if k % self.params.ik_period == 0:
                    if mode == "compliant":
                        self._q_r = self._robot_state()[0]
                    else:
                        self._update_q_r()
                self._slow_update()
            elif k % human_period == human_phase:
                self._human_update()
            if prof is not None:
                t1 = _perf()
                prof[0] += t1 - t0
            # --- robot: read encoders (and the flange state), impedance law, send torques
            q_l, qd_l, _, _ = zip(*self._joint_states())
            self._qd_last = qd_l
            if taylor:
                # ndarray.dot: the same BLAS call as @, with less dispatch
                tau = self._Gt.dot(np.array(q_l + qd_l + (self._t - self._t0,)))
                tau += self._ct
            else:
                tau = self._exact_law(q_l, qd_l)
            if max(qd_l) > vc or min(qd_l) < -vc:
                P = self.params
                tau += velocity_limit_torque(np.array(qd_l), P.velocity_limit_gain, P.velocity_limit_fraction)
            tl = tau.tolist()
            if any(map(_gt, map(abs, tl), _TORQUE_LIMITS)):      # saturated: clip (NaN stays NaN)
                np.minimum(tau, lim, out=tau)
                np.maximum(tau, neg_lim, out=tau)
                tl = tau.tolist()
            # the torque-rate statistics are summed once a block (see _flush_torque_rate)
            taus = self._taus
            taus += tl
            if len(taus) == 7 * _TAU_BLOCK:
                self._flush_torque_rate()
            self._tau = tau
            send(robot, rj, torque, forces=tl, physicsClientId=c)
            # --- the person (torques of the last human update; damping is PyBullet's)
            send(body, hj, torque, forces=self._tau_h, physicsClientId=c)
            if self._push is not None:
                # At the forearm's centre of mass (in WORLD_FRAME the position is a world point).
                com = p.getLinkState(body, _H_FOREARM, physicsClientId=c)[0]
                p.applyExternalForce(body, _H_FOREARM, self._push, com, p.WORLD_FRAME, physicsClientId=c)
            if prof is not None:
                t2 = _perf()
                prof[1] += t2 - t1
            simulate(physicsClientId=c)
            self._st = None
            if prof is not None:
                prof[2] += _perf() - t2
                prof[3] += 1
            # --- bookkeeping (plain floats: the same values numpy gives, at a tenth of the cost)
            self._k = k = k + 1
            self._t += DT
            self._n += 1
            if k % 10 == 0:
                m = min(map(_sub, _JOINT_LIMITS, map(abs, q_l)))
                self._min_margin = min(self._min_margin, math.degrees(m))
                self._max_vel_ratio = max(self._max_vel_ratio,
                                          max(map(_truediv, map(abs, qd_l), _VELOCITY_LIMITS)))
                if any(map(_ge, map(abs, tl), _TORQUE_LIMITS)):
                    self._n_saturated += 1

    def _exact_law(self, q_l, qd_l):
        """The impedance law at the flange's exact pose (``controller.pose = "exact"``)."""
        ls = p.getLinkState(self.robot, 7, 1, 1, physicsClientId=self.cid)
        x, y, z = ls[4]  # link frame = flange (its COM is at its origin)
        bx, by, bz, bw = ls[5]
        ax, ay, az, aw = self._qr_quat
        # q_err = q_ref * conj(q): the rotation R_r R^T, as a rotation vector
        ew = aw * bw + ax * bx + ay * by + az * bz
        ex = -aw * bx + ax * bw - ay * bz + az * by
        ey = -aw * by + ax * bz + ay * bw - az * bx
        ez = -aw * bz - ax * by + ay * bx + az * bw
        if ew < 0.0:
            ew, ex, ey, ez = -ew, -ex, -ey, -ez
        sn = math.sqrt(ex * ex + ey * ey + ez * ez)
        f = 2.0 * math.atan2(sn, ew) / sn if sn > 1e-12 else 2.0
        zf = [x, y, z, f * ex, f * ey, f * ez]
        zf += ls[6]
        zf += ls[7]
        zf += q_l
        zf += qd_l
        zf.append(self._t - self._t_r)
        tau = self._G @ np.array(zf)
        tau += self._c
        return tau

    def _flush_torque_rate(self):
        """Add the block of torques since the last flush to the torque-rate sum: the same
        sequence of additions as adding each step's squared change as it comes."""
        taus = self._taus
        if taus:
            rows = np.array(self._tau_prev + taus).reshape(-1, 7)
            d = rows[1:] - rows[:-1]
            d *= d
            self._tau_rate_sq = np.add.reduce(np.vstack([self._tau_rate_sq[None], d]), axis=0)
            self._tau_prev = taus[-7:]
            self._taus = []

    def joint_positions(self):
        """Robot joint encoder values (rad), without the encoder noise (the simulator's)."""
        return self._robot_state()[0]

    def estimate(self):
        """Estimated shoulder state [AR, PE, SE] deg: robot encoders -> own FK
        (:func:`bullet_therapy.iiwa.fk`) -> brace tie -> shoulder frame (GH centre where the
        placement puts it, or where :meth:`set_gh_center` put it) ->
        :func:`bullet_therapy.shoulder.shoulder_state`. The encoders carry
        ``encoder_noise_deg`` of noise."""
        q = self._read_encoders()
        p_f, R_f = iiwa.fk(q)
        p_e = p_f + R_f @ self._off if self._has_off else p_f
        R_e = R_f @ self._E
        RT = self._R_pl_T
        # shoulder_state's one-pose path without its argument checks (these are ours)
        a = _state_of_one_pose((RT @ (p_e - self._gh)).tolist(), (RT @ R_e).tolist(), self.side,
                               self._alpha_prev)
        self._alpha_prev = a
        return a

    def safety_readings(self):
        """``(flange speed m/s, force on the brace N, state finite)`` for the limit monitor:
        the brace constraint's force and the flange's linear speed, and whether the robot's
        and the person's joint states are all finite (a runaway simulation is not)."""
        # The flange's linear velocity is J_v qd with the Jacobian of the last slow update
        # (at most 40 ms old): the speed limit needs no extra simulator query.
        v = self._Jv.dot(self._qd_last)
        speed = math.sqrt(float(v.dot(v)))
        f = p.getConstraintState(self.constraint, physicsClientId=self.cid)
        force = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        finite = math.isfinite(speed) and math.isfinite(force) and all(map(math.isfinite, self._tau.tolist()))
        return speed, force, finite

    def push(self, force_n=None):
        """The person pushes on the brace with ``force_n`` (world frame, N) at every step
        from now on; None stops pushing. (How a test makes someone overpower the robot.)"""
        self._push = None if force_n is None else [float(v) for v in force_n]

    def ground_truth(self):
        """The simulated arm's joint values [AR, PE, SE] deg (the true shoulder state)."""
        st = p.getJointStates(self.body, self._hj, physicsClientId=self.cid)   # PE, SE, AR
        return np.array([math.degrees(st[2][0]), math.degrees(st[0][0]), math.degrees(st[1][0])])

    def brace_error(self):
        """How far the brace constraint is from rigid: (position mm, angle deg) between the
        flange's elbow frame and the arm's elbow frame."""
        ls = p.getLinkState(self.robot, iiwa.FLANGE_LINK, computeForwardKinematics=1, physicsClientId=self.cid)
        R_f = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        p_e, R_e = self.true_tie.elbow_from_ee(np.array(ls[4]), R_f)
        hs = p.getLinkState(self.body, _H_FOREARM, computeForwardKinematics=1, physicsClientId=self.cid)
        R_h = np.array(p.getMatrixFromQuaternion(hs[5])).reshape(3, 3)
        p_h = np.array(hs[4]) + R_h @ np.array([0.0, -self.human.brace_offset_m, 0.0])
        ang = math.degrees(np.linalg.norm(iiwa.rotvec_from_matrix(R_e @ R_h.T)))
        return float(np.linalg.norm(p_e - p_h) * 1000.0), ang

    def _flushed_torque_rate(self):
        self._flush_torque_rate()
        return self._tau_rate_sq

    def status(self):
        """A snapshot: mode, gains, last torques, reference, estimate, truth, errors and the
        statistics since the last settle (torque-rate RMS, joint margin, velocity use)."""
        est = self.estimate()
        true = self.ground_truth()
        n = max(self._n, 1)
        return {
            "mode": self._mode,
            "t_s": self._t,
            "stiffness": ((0.0, 0.0) if self._mode == "compliant"
                          else (self.params.k_translation, self.params.k_rotation)),
            "damping": self.params.damping,
            "tau_nm": self._tau.copy(),
            "tau_human_nm": np.array(self._tau_h),
            "alpha_ref_deg": self._alpha_ref.copy(),
            "alpha_hat_deg": est,
            "alpha_true_deg": true,
            "tracking_error_deg": self._alpha_ref - true,
            "estimation_error_deg": est - true,
            "tau_rate_rms_nm_s": np.sqrt(self._flushed_torque_rate() / n) / DT,
            "min_joint_margin_deg": self._min_margin,
            "max_velocity_fraction": self._max_vel_ratio,
            "saturated_samples": self._n_saturated,  # 10 ms samples with a torque at its limit
            "steps": self._n,
        }

    # -- PyBullet's own window ---------------------------------------------------------
    def elbow_world(self, alpha_deg):
        """Where the elbow is at shoulder state ``alpha_deg`` ((3,) or (N, 3)), robot base frame,
        for the GH centre the estimate assumes."""
        p_s, _ = elbow_pose(np.asarray(alpha_deg, dtype=float), self.side, self.L)
        return self._gh + p_s @ self._R_pl.T

    def show_path(self, alpha_path_deg):
        """Draw the task's path (the elbow's, blue) in PyBullet's window."""
        if not self.gui:
            return
        pts = self.elbow_world(np.asarray(alpha_path_deg, dtype=float).reshape(-1, 3))
        for a, b in zip(pts[:-1].tolist(), pts[1:].tolist()):
            p.addUserDebugLine(a, b, [0.1, 0.4, 1.0], 2.0, physicsClientId=self.cid)

    def show_state(self, alpha_hat_deg, intensity):
        """Extend the estimated elbow's trail (red) and colour the arm by the discomfort
        pressed (grey at 0 through red to yellow at 1, the map's 'hot' scale), in PyBullet's
        window: what the map records, seen in 3-D."""
        if not self.gui:
            return
        here = self.elbow_world(alpha_hat_deg).tolist()
        if self._trail_last is not None:
            p.addUserDebugLine(self._trail_last, here, [0.9, 0.1, 0.1], 3.0, physicsClientId=self.cid)
        self._trail_last = here
        i = float(intensity) if intensity == intensity else 0.0
        colour = ([0.85, 0.7, 0.6, 1.0] if i <= 0.02
                  else [1.0, min(1.0, 2.0 * max(i - 0.5, 0.0)), 0.0, 1.0] if i > 0.5
                  else [0.5 + i, 0.1, 0.1, 1.0])
        for link in (2, 3):                  # the humerus and the forearm
            p.changeVisualShape(self.body, link, rgbaColor=colour, physicsClientId=self.cid)

    @property
    def renderer(self):
        """What draws `camera_image`: PyBullet's OpenGL renderer in its own window's context,
        or in an EGL context without a window (``renderer="auto"`` on a hardware GL, or
        ``"egl"``), else TinyRenderer on the CPU."""
        if self.gui:
            return "OpenGL (PyBullet's window)"
        if self._gl:
            return f"OpenGL (EGL, {self._gl.split(' (')[0]})"
        return "TinyRenderer"

    def camera_image(self, width=320, height=240, distance=1.9, yaw=150.0, pitch=-20.0):
        """A small RGB view of the robot and the person, ``(height, width, 3)`` uint8.

        Drawn by `renderer`. Measured at 320 x 240 on 2 cores (bench/bench_pybullet_window.py):
        TinyRenderer ~6 ms, EGL on Mesa's llvmpipe ~15-25 ms, hence "auto" keeps EGL only on a
        hardware GL. From the viewpoint of PyBullet's own window (a therapist standing in front
        of the person and the robot). The GUI calls it at about 10 Hz."""
        target = list(self.placement.p * 0.5)
        view = p.computeViewMatrixFromYawPitchRoll(target, distance, yaw, pitch, 0.0, 2)
        proj = p.computeProjectionMatrixFOV(50.0, width / height, 0.05, 10.0)
        hardware = self.gui or self._gl is not None
        args = dict(renderer=p.ER_BULLET_HARDWARE_OPENGL if hardware else p.ER_TINY_RENDERER,
                    flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.cid)
        if self._gl is not None:
            with _Silenced():               # the EGL plugin names its GL vendor on stdout
                _, _, rgba, _, _ = p.getCameraImage(int(width), int(height), view, proj, **args)
        else:
            _, _, rgba, _, _ = p.getCameraImage(int(width), int(height), view, proj, **args)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(int(height), int(width), 4)
        return np.ascontiguousarray(rgba[:, :, :3])

    def close(self):
        if not self._closed:
            try:
                with _Silenced():           # the EGL plugin says goodbye on stdout
                    p.disconnect(physicsClientId=self.cid)
            except p.error:  # pragma: no cover
                pass
            if self._tmpdir is not None:
                self._tmpdir.cleanup()
            self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


class ShoulderCalibration:
    """One calibration motion of :meth:`TherapyWorld.calibrate_shoulder`, run piece by piece:
    `advance` until `done`, then `finish` (fit, check, use the centre, settle back). Built by
    :meth:`TherapyWorld.calibration`, which checks the motion's reachability and settles the
    arm at the start pose.

    Attributes: ``waypoints_deg`` (the motion), ``task`` (its timing, a
    :class:`bullet_therapy.tasks.Task`), ``motion_s`` (its length), ``t`` (time into it).
    """

    def __init__(self, world, start_deg, rom_deg, amplitude_deg, speed_deg_s, t_s):
        self.world = w = world
        self.start_deg = check_state(start_deg, what="calibration start state")
        rom = RANGES_DEG if rom_deg is None else rom_deg
        lo, hi = np.array([r[0] for r in rom], float), np.array([r[1] for r in rom], float)
        self.n_sub = int(round(t_s / DT))
        if self.n_sub < 1:
            raise ValueError(f"t_s: must be at least the 1 ms physics step, got {t_s!r}")
        self._mode0 = w.mode
        w.set_mode("therapy")
        err = None
        for amp in dict.fromkeys((float(amplitude_deg), min(float(amplitude_deg), MIN_AMPLITUDE_DEG))):
            wp = calibration_waypoints(self.start_deg, lo, hi, amp)
            task = Task("calibration", self.start_deg, wp, speed_deg_s, rom_deg=tuple(zip(lo, hi)))
            try:
                w.check_path(task.path())
                break
            except UnreachableError as e:
                err = e
        else:
            w.set_mode(self._mode0)
            raise UnreachableError(f"shoulder calibration motion: {err}", err.index, err.state_deg,
                                   err.margin_deg)
        self.amplitude_deg = amp
        self.waypoints_deg = wp
        self.task = task
        self.motion_s = task.path_duration_s
        w.settle(self.start_deg)
        self._table = task.reference(DT * np.arange(int(np.ceil(self.motion_s / DT)) + 2))
        self._k = 0                       # physics steps so far
        self._n_total = len(self._table[0]) - 1
        self._R, self._p = [], []
        self._record()
        self.finished = False

    @property
    def t(self):
        return self._k * DT

    @property
    def done(self):
        return self._k >= self._n_total

    @property
    def progress(self):
        return min(self._k / max(self._n_total, 1), 1.0)

    def _record(self):
        p_f, R_f = iiwa.fk(self.world._read_encoders())
        self._p.append(p_f)
        self._R.append(R_f)

    def advance(self, n_samples=1):
        """Run up to ``n_samples`` samples of the motion (``t_s`` of physics each), recording
        the flange pose after each. Returns the samples run."""
        w, (refs, rates) = self.world, self._table
        ran = 0
        while ran < n_samples and not self.done:
            k1 = min(self._k + self.n_sub, self._n_total)
            for k in range(self._k + 1, k1 + 1):
                w.step(refs[k], rates[k])
            self._k = k1
            self._record()
            ran += 1
        return ran

    def poses(self):
        """The recorded flange poses: ``(R (N, 3, 3), p (N, 3))``, robot base frame."""
        return np.array(self._R), np.array(self._p)

    def fit(self):
        """The SCoRE fit of the poses recorded so far."""
        return score_fit(*self.poses())

    def finish(self, check=True, **limits):
        """Fit; with ``check`` refuse inconsistent data (:class:`CalibrationError`, ``limits``
        go to :func:`check_calibration`); else use the centre (:meth:`TherapyWorld.set_gh_center`,
        L the fitted distance to the elbow frame). Settles back at the start pose in the mode the
        world was in. Returns ``(fit, motion_s)``."""
        w = self.world
        try:
            fit = self.fit()
            if check:
                check_calibration(fit, **limits)
            elbow_local = np.asarray(fit.center_local_m) - np.asarray(w.tie.offset_m, dtype=float)
            w.set_gh_center(fit.center_m, upper_arm_m=float(np.linalg.norm(elbow_local)))
            w.gh_fit = (fit, self.motion_s)
        finally:
            self.abort()
        return fit, self.motion_s

    def abort(self):
        """Stop here: settle back at the start pose in the mode the world was in."""
        if self.finished:
            return
        self.finished = True
        w = self.world
        w.set_mode("therapy")
        w.settle(self.start_deg)
        w.set_mode(self._mode0)
