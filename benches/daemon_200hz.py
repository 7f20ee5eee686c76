"""The configuration the load and latency benchmarks run `aadc run` with: the cycle,
ATTITUDE_QUATERNION and the motor outputs at 200 Hz, the rate the README's CPU and
sample-to-Sync-Write figures are stated at. One copy, so that every benchmark measures the same
daemon."""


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
