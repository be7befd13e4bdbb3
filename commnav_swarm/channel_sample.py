"""``commnav channel sample``: the base link's SNR along a line, as a robot placed at each point would see it.

For every point the table gives the *true* instantaneous SNR (what the channel proxy would decide that robot's
packets on: Eq. 10 plus the scenario's multipath at that point and step), the *believed* SNR (the map the nodes
plan with, at the map cell holding the point), the *mean* SNR (Eq. 10 alone, at the point itself) and the
*margin*, the mean SNR above the base threshold γ_t (``channel.base_threshold_db``: the summary's
``uplink_margin_db`` at that place, see :mod:`commnav_swarm.metrics`). With
``sum_of_sinusoids`` the true SNR fades over centimetres; with ``static_field`` it is constant over each map cell;
with ``per_packet`` it is the mean plus one draw of the robot's link for the step, the same at every point.
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from commnav_swarm.environment import channel_model, learned_prior
from commnav_swarm.errors import UsageError
from commnav_swarm.paths import output_file
from commnav_swarm.scenario import PRESETS, Scenario

COLUMNS = ("distance_m", "x_m", "y_m", "true_snr_db", "believed_snr_db", "mean_snr_db", "margin_db")
"""The CSV header: distance along the line from its start, the point, its three SNRs in dB and the mean SNR's
margin over γ_t in dB."""

MAX_POINTS = 1_000_000
_CHUNK = 8192  # points per evaluation: bounds the (points × waves) phase array


def sample_line(
    s: Scenario, from_m: tuple[float, float], to_m: tuple[float, float], points: int, *, robot: int = 0, step: int = 0
) -> np.ndarray:
    """The (points, 7) table of :data:`COLUMNS` for ``points`` evenly spaced points from ``from_m`` to ``to_m``
    (both included), robot ``robot`` standing at each in turn at step ``step``.

    Raises ValueError naming the option for a line that leaves the workspace, fewer than 2 or more than
    :data:`MAX_POINTS` points, a robot the scenario does not have or a negative step.
    """
    if not 2 <= points <= MAX_POINTS:
        raise ValueError(f"--points must be an integer in [2, {MAX_POINTS}], not {points}")
    if not 0 <= robot < len(s.robots):
        raise ValueError(f"--robot must be in [0, {len(s.robots) - 1}] (the scenario has {len(s.robots)}), not {robot}")
    if step < 0:
        raise ValueError(f"--step must be >= 0, not {step}")
    radius_m = s.workspace.radius_m
    for option, (x, y) in (("--from", from_m), ("--to", to_m)):
        if math.hypot(x, y) > radius_m:
            raise ValueError(f"{option} ({x:g}, {y:g}) m lies outside the workspace (radius {radius_m:g} m)")
    channel = channel_model(s)
    start, end = np.asarray(from_m, dtype=float), np.asarray(to_m, dtype=float)
    fraction = np.linspace(0.0, 1.0, points)
    line = start + fraction[:, None] * (end - start)
    true_db = np.empty(points)
    for i in range(0, points, _CHUNK):
        chunk = line[i : i + _CHUNK]
        true_db[i : i + _CHUNK] = channel.base_snr_db([robot] * len(chunk), chunk, step)[1]
    distance_m = fraction * float(np.hypot(*(end - start)))
    if s.channel.knowledge == "learned":  # the map of the site survey, which the nodes start with
        _, prior = learned_prior(s, channel)
        believed = np.concatenate([prior.predict(line[i : i + _CHUNK])[0] for i in range(0, points, _CHUNK)])
    else:
        believed = channel.believed_snr_db(line)
    mean_db = channel.base_mean_snr_db(line)
    margin_db = mean_db - s.channel.base_threshold_db
    return np.column_stack([distance_m, line, true_db, believed, mean_db, margin_db])


def write_csv(table: np.ndarray, path: Path) -> None:
    """Write the table with the :data:`COLUMNS` header; atomically, so a failure never leaves half a file (an
    existing file of that name is replaced: the user asked for it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(COLUMNS)
            writer.writerows(table.tolist())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_output(out: Path, scenario_source: str, overwrite: bool = False) -> None:
    """Raise ValueError (a UsageError) for an output path that is the scenario file itself, a folder, or under a
    file, or that exists unless ``overwrite`` (``--force``); create its folder."""
    source = Path(scenario_source)
    is_file = scenario_source not in PRESETS and source.is_file()  # a preset name is never a local file
    if is_file and out.exists() and source.resolve() == out.resolve():
        raise UsageError(f"--out {out}: is the scenario file; the scenario is never overwritten")
    output_file(out, "--out", overwrite=overwrite, force_flag="--force")
