"""The SITL's truth file (`aadc-sitl --truth-out`) against the daemon's disturbance estimate: one
rule for how far τ̂_lum is from the scenario's true disturbance, for the tests that fly
`aadc-sitl` and compare a flight log or a replay's trace with it."""

import csv
import math


def read(path):
    """The rows of a CSV file (a truth file, a flight log, a trace) as dicts."""
    with open(path) as f:
        return list(csv.DictReader(f))


def estimate_error(truth, rows, scenario_time_s, window_s, keep=lambda row: True):
    """RMS of τ̂_lum − the true disturbance (roll, pitch), over the `rows` (with `tau_lum_x_nm`,
    `tau_lum_y_nm`) whose scenario time `scenario_time_s(row)` lies in `window_s` (from, to) and
    that `keep` keeps; the disturbance is the truth sample's nearest in time. Returns that RMS,
    the disturbance's RMS over the same rows, and how many rows counted (RMS NaN when none)."""
    truth_t = [float(r["t_s"]) for r in truth]

    def disturbance(t):
        i = min(range(len(truth_t)), key=lambda k: abs(truth_t[k] - t))
        return float(truth[i]["dist_roll_nm"]), float(truth[i]["dist_pitch_nm"])

    lo, hi = window_s
    err = dist = n = 0.0
    for r in rows:
        t = scenario_time_s(r)
        if not lo <= t <= hi or not keep(r):
            continue
        d = disturbance(t)
        est = float(r["tau_lum_x_nm"]), float(r["tau_lum_y_nm"])
        err += sum((e - x) ** 2 for e, x in zip(est, d))
        dist += sum(x * x for x in d)
        n += 1
    if n == 0:
        return math.nan, math.nan, 0
    return math.sqrt(err / n), math.sqrt(dist / n), int(n)
