"""The run summary as a typed record: what ``commnav sim --json`` prints, ``Run.summary`` holds and sweeps save.

:func:`commnav_swarm.history.summary` computes it from a run's history (every figure is defined in
:mod:`commnav_swarm.metrics`); everything else reads its attributes. The JSON object is the field order and names
below (the README documents them and users parse them): :func:`to_json` writes exactly what the summary dict of
earlier versions wrote, and :func:`from_builtins` reads such an object back, validated. Per-robot lists have one
entry per robot of the scenario (index j), ``None`` where nothing was known (a robot never alive, a NaN).
"""

from __future__ import annotations

import json
from typing import Any

import msgspec


class Final(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Where the run ended: after the last completed step K−1 (at the start when no step completed)."""

    sweet_spot_error_m: list[float | None]
    """Per robot, e_j[K−1] = | ‖q_j[K] − x[K−1]‖ − r_s | [m]; None for a robot whose position is not known."""
    positions_m: list[list[float | None]]
    """Per robot, q_j[K] as ``[x, y]`` [m]; ``[None, None]`` for a lost robot."""
    target_m: list[float | None]
    """The target's true position x[K−1] as ``[x, y]`` [m]."""
    estimate_m: list[float | None] | None
    """The base's estimate x̂[K−1|K−1] as ``[x, y]`` [m]; None when no step completed."""


class UplinkMargin(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Per robot, the uplink margin γ̄_b(q_j[k]) − γ_t over the second half of the run and its live steps [dB]
    (:func:`commnav_swarm.metrics.uplink_margin_db`); None for a robot never alive then."""

    median: list[float | None]
    """The median margin per robot [dB]."""
    p5: list[float | None]
    """The 5th percentile (:data:`commnav_swarm.metrics.MARGIN_PERCENTILE`) of the margin per robot [dB]."""


class OperatingPoint(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Which regime the run is in (:func:`commnav_swarm.metrics.operating_point`); None throughout when no robot
    was alive in the second half."""

    margin_db: float | None
    """The median over the robots of their median uplink margin [dB]."""
    rayleigh_loss: float | None
    """The share of packets a still robot at that margin loses under Rayleigh fading (K = 0) [fraction]."""
    regime: str | None
    """"constrained" where that loss is considerable (≥ 5 %), else "wide"."""


class SafeDisc(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The safe disc the base planned with (the communication constraint of the controller)."""

    center_m: list[float]
    """Its centre ``[x, y]`` [m]."""
    radius_m: float
    """Its radius [m]."""
    holds_sweet_spot_ring: bool
    """Whether the disc holds the whole sweet-spot ring around the target's path (False: the scenario allowed a
    disc that cuts it)."""


class Packets(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The channel's decisions over the run, every packet kind together."""

    sent: int
    """Packets the channel decided on [count]."""
    delivered: int
    """Of those, the ones delivered [count]."""


class Uplinks(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Where the uplinks went: one is due per robot of the world's roster per step, and it was delivered, dropped by
    the channel or never decided on (``due = delivered + dropped + missed``). ``dropped`` is the channel's loss,
    ``missed`` the emulator's own: under the real-time clock a node that was late (its outbox never sent or past the
    deadline) loses the uplink before the channel sees it."""

    due: int
    """Robot-steps in the world's roster: the uplinks the base should have had a decision on [count]."""
    delivered: int
    """Of those, the ones the channel delivered to the base [count]."""
    dropped: int
    """Of those, the ones the channel decided on and dropped: the channel's losses [count]."""
    missed: int
    """Of those, the ones the channel never decided on because the robot sent no outbox in time (the sum of
    :attr:`Summary.missed_uplinks`): the emulator's losses, not the channel's; 0 under lockstep [count]."""
    missed_fraction: float | None
    """``missed / due``: the share of the uplinks a late node lost [0…1]; None when none was due."""


class Summary(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One run's figures (``commnav sim --json``); defined in :mod:`commnav_swarm.metrics`.

    Two runs are the same run when their :attr:`history_sha256` agree."""

    scenario: str
    """The scenario's name (``name`` of the scenario file, or the preset)."""
    mode: str
    """``centralized`` or ``decentralized``."""
    seed: int
    """The run's seed."""
    steps: int
    """Steps that completed, K [count] (fewer than :attr:`steps_planned` for an interrupted or recovered run)."""
    robots: int
    """Robots of the scenario, N [count] (every per-robot list has N entries)."""
    sweet_spot_radius_m: float
    """The sweet-spot radius r_s [m]."""
    final: Final
    """Where the run ended."""
    steps_planned: int
    """The scenario's steps [count]."""
    connected_fraction: list[float | None]
    """Per robot, the share of all K steps in which its uplink reached the base (steps after its loss count as not
    connected) [0…1]."""
    connected_fraction_alive: list[float | None]
    """Per robot, the share of its live steps in which its uplink reached the base [0…1]; None if never alive."""
    min_clearance_m: float | None
    """The smallest gap over the run between a robot's body and another body, an obstacle or the workspace edge
    [m] (negative: a collision); None if no position is known."""
    min_disc_margin_m: float | None
    """The smallest gap over the run between a robot's body and the safe disc's edge, inside it [m] (negative: the
    body left the disc); None if no position is known."""
    uplink_margin_db: UplinkMargin
    """The base link's mean-SNR margin over γ_t per robot, median and 5th percentile over the second half [dB]."""
    operating_point: OperatingPoint
    """Where the robots settled: the median margin, its Rayleigh loss and the regime ("constrained" / "wide")."""
    rmse_m: float | None
    """RMSE of the base's estimate against the target over the second half of the run [m]."""
    convergence_step: int | None
    """The first step from which every live robot stays within the convergence share of r_s to the end; None if
    never."""
    time_avg_sweet_spot_error_m: float | None
    """The mean sweet-spot error over the live robots and the second half of the run [m]."""
    random_search_steps: list[int]
    """Per robot, the live steps it moved by random search instead of the navigation function (centralized; 0
    decentralized) [count]."""
    shield_activations: list[int]
    """Per robot, the steps the safety shield shortened its move [count]."""
    safe_disc: SafeDisc
    """The safe disc the base planned with."""
    packets: Packets
    """The channel's decisions over the run."""
    map_rmse_db_start: float
    """RMSE of the map the base plans with at step 0 against the true SNR map over the workspace [dB]."""
    map_rmse_db: float
    """The same for the last map the base held [dB] (equal to the start unless the map is learned)."""
    late_fraction: float | None
    """Real-time clock: the share of the envelopes with a step deadline that arrived after it [0…1]; None under
    lockstep."""
    missed_uplinks: list[int]
    """Per robot, the steps it was in the roster but sent no uplink the channel could decide on [count]."""
    uplinks: Uplinks
    """Every uplink due, as delivered, dropped by the channel or missed by a late node (the emulator's lateness
    apart from the channel's losses)."""
    late_envelopes: int | None
    """Real-time clock: the envelopes that arrived after their step's deadline (the numerator of
    :attr:`late_fraction`) [count]; None under lockstep."""
    lost_robots: list[int]
    """Indices of the robots the world lost during the run, sorted."""
    rejected: dict[str, dict[str, int]]
    """Node → reason → count of the inputs each node rejected (from its ``stopped`` event), and under ``recorder``
    what the recording filed under ``/_rejected``; empty in process."""
    history_sha256: str
    """SHA-256 of the run's history arrays (hex): the same scenario and seed give the same digest."""


def to_builtins(summary: Summary) -> dict[str, Any]:
    """The summary as plain dicts and lists, in field order (the mapping form: ``json.dumps`` of it is
    :func:`to_json`)."""
    out: dict[str, Any] = msgspec.to_builtins(summary)
    return out


def to_json(summary: Summary, **extra: Any) -> str:
    """The JSON object of ``commnav sim --json`` (``extra`` keys appended, e.g. ``mcap`` of ``commnav up``):
    ``json.dumps`` of :func:`to_builtins`, so the text is that of the summary dict of earlier versions."""
    return json.dumps({**to_builtins(summary), **extra})


def from_builtins(obj: Any) -> Summary:
    """A summary from its mapping form (a decoded ``--json`` object, a sweep's saved run); raises
    ``msgspec.ValidationError`` naming the first field that is missing or of the wrong type."""
    return msgspec.convert(obj, Summary)
