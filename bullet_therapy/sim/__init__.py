"""The simulation (rank 1 of the shell): the only home of pybullet.

- `world`: :class:`~bullet_therapy.sim.world.TherapyWorld`, the robot, the person and the brace
  in one world; what the rest of the project builds and calls.
- `controller`: the controller's gains (`ControllerParams`) and `Controller`, the hot path
  (the 1 kHz `steps`, the slow update, the impedance law).
- `connection`: the PyBullet client, its silencing, the EGL renderer, `assets_dir`, `DT`.
- `human`: the simulated person: `HumanArm`, its URDF, `SimulatedPerson` (body and torques).
- `brace`: the constraint that ties the forearm to the flange, and how rigid it is.
- `estimator`: the shoulder state from the robot's own encoders and kinematics.
- `posture`: the start pose's IK and the checked joint path the null-space posture follows.
- `calibration`: the shoulder calibration motion and its SCoRE fit of the GH centre.
- `view`: PyBullet's window (path, trail, colours) and the camera picture.
- `ik_cache`: IK answers kept on disk between processes.
- `display_probe`: whether PyBullet's window can open here, asked in a child process.
"""
