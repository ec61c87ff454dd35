"""What `trials.loop.TrialLoop` asks of its world, as a `typing.Protocol`.

The real world is `bullet_therapy.sim.world.TherapyWorld` (PyBullet). The protocol is written out
so that another world (the tests' kinematic ``FakeWorld``) can stand in for the loop without
importing PyBullet, and a check (``isinstance(world, World)``) can say whether one fits.
This module imports nothing heavy on purpose.

The loop also reads three attributes when they exist (`getattr`, None when absent), for the
file's metadata: ``gh_center_m`` (a 3-vector, m), ``gh_calibration`` (a dict or None) and
``gh_offset_mm`` (a 3-vector or None). They are not part of the protocol, since a world
without a shoulder model has none of them.
"""

from __future__ import annotations

from typing import Any, Protocol, Sequence, Tuple, runtime_checkable


@runtime_checkable
class World(Protocol):
    """The calls `trials.loop.TrialLoop` makes on its world (angles in degrees, [AR, PE, SE])."""

    def check_path(self, alpha_path_deg: Any) -> Any:
        """Raise `reachability.UnreachableError` if the robot cannot follow the path."""

    def settle(self, alpha_deg: Sequence[float]) -> Any:
        """Put robot and arm at ``alpha_deg`` at rest (not logged)."""

    def set_mode(self, mode: str) -> None:
        """``"therapy"``, ``"hold"``, ``"compliant"`` (or another `SessionConfig.mode`)."""

    def step(self, alpha_ref_deg: Sequence[float], alpha_ref_vel_deg_s: Sequence[float] = ...) -> None:
        """One 1 ms physics step (the loop idles with it)."""

    def steps(self, alpha_refs_deg: Sequence[Sequence[float]],
              alpha_ref_vels_deg_s: Sequence[Sequence[float]]) -> None:
        """One 1 ms step per reference and its rate, in order (a 10 ms sample)."""

    def estimate(self) -> Any:
        """The estimated shoulder state, a numpy array of 3 (what the map is drawn at)."""

    def ground_truth(self) -> Any:
        """The true shoulder state, a numpy array of 3."""

    def safety_readings(self) -> Tuple[float, float, bool]:
        """``(flange speed m/s, brace force N, state finite)`` for `safety.LimitMonitor`."""

    def status(self) -> dict:
        """A plain dict a front end shows (``mode`` at least)."""

    def camera_image(self, width: int, height: int) -> Any:
        """An RGB picture (height, width, 3) of the scene."""
