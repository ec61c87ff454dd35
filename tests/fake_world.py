"""A world without physics for `trials.loop.TrialLoop` tests that need no PyBullet.

It follows `bullet_therapy.world_interface.World` with the simplest kinematics: the arm is
exactly where the reference puts it, so the estimate and the ground truth are both the last
commanded reference; the safety readings are benign (still, no force, finite) unless a test
sets ``speed_m_s`` or ``force_n``. It records what the loop asked of it, for the tests to read.
"""

from __future__ import annotations

import numpy as np


class FakeWorld:
    """Kinematics only: the state follows the reference exactly."""

    def __init__(self, start_deg=(0.0, 0.0, 90.0)):
        self.alpha = np.array(start_deg, dtype=float)
        self.mode = None
        self.modes = []                 # every mode set, in order
        self.checked = None             # the path given to `check_path`
        self.n_steps = 0                # 1 ms steps taken (steps and step)
        self.speed_m_s = 0.0
        self.force_n = 0.0

    def check_path(self, alpha_path_deg):
        self.checked = np.asarray(alpha_path_deg, dtype=float)

    def settle(self, alpha_deg):
        self.alpha = np.array(alpha_deg, dtype=float)

    def set_mode(self, mode):
        self.mode = mode
        self.modes.append(mode)

    def step(self, alpha_ref_deg, alpha_ref_vel_deg_s=(0.0, 0.0, 0.0)):
        self.steps((alpha_ref_deg,), (alpha_ref_vel_deg_s,))

    def steps(self, alpha_refs_deg, alpha_ref_vels_deg_s):
        if self.mode == "hold" or not len(alpha_refs_deg):
            self.n_steps += len(alpha_refs_deg)
            return
        self.alpha = np.array(alpha_refs_deg[-1], dtype=float)
        self.n_steps += len(alpha_refs_deg)

    def estimate(self):
        return self.alpha.copy()

    def ground_truth(self):
        return self.alpha.copy()

    def safety_readings(self):
        return self.speed_m_s, self.force_n, True

    def status(self):
        return {"mode": self.mode, "steps": self.n_steps}

    def camera_image(self, width, height):
        return np.zeros((height, width, 3), dtype=np.uint8)
