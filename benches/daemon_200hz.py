"""The configuration the load and latency benchmarks run `aadc run` with: the cycle,
ATTITUDE_QUATERNION and the motor outputs at 200 Hz, the rate the README's CPU and
sample-to-Sync-Write figures are stated at, and what its AADC_STATE telemetry says. One copy,
so that every benchmark measures the same daemon."""

# AADC_STATE's value while the swing runs (interfaces.md).
ACTIVE = 1.0


def active_share(states):
    """The share of AADC_STATE samples `states` that say the swing ran (0 when there are none)."""
    return sum(1 for s in states if s == ACTIVE) / max(len(states), 1)


def config(daemon="", mavlink=""):
    """The daemon's TOML; `daemon` and `mavlink` are extra lines (each ending in a newline)
    for its [daemon] and [mavlink] tables."""
    return f"""
[daemon]
cycle_hz = 200.0
{daemon}[mavlink]
attitude_hz = 200.0
actuator_hz = 200.0
{mavlink}"""
