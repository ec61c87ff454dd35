"""What every fuzzer shares (`fuzz`, `fuzz_json`): the count of one door's outcomes."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Outcome"]


@dataclass
class Outcome:
    """Counts of one fuzzer's run, and the first few crashes with their inputs."""

    door: str
    accepted: int = 0
    refused: int = 0
    crashed: int = 0
    crashes: list = field(default_factory=list)
    peak_mb: float = 0.0         # subprocess doors: the largest resident memory of any case
    slowest_s: float = 0.0

    @property
    def tried(self):
        return self.accepted + self.refused + self.crashed

    def crash(self, what, exc):
        self.crashed += 1
        if len(self.crashes) < 5:
            self.crashes.append(f"{what!r:.200}: {type(exc).__name__}: {exc}")

    def __str__(self):
        return (f"{self.door:14s} {self.tried:7d} tried  {self.accepted:7d} accepted  "
                f"{self.refused:7d} refused  {self.crashed:3d} crashed")


def _one_line(message):
    return "\n" not in str(message) and str(message).strip() != ""
