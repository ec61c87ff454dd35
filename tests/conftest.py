"""Shared test set-up."""

from hypothesis import HealthCheck, settings

# These machines are shared and noisy: no per-example deadline, no "too slow" health check.
settings.register_profile("noisy", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("noisy")
