"""The full history of a run, assembled from the messages the nodes published, its digest and its summary.

The simulator and the Zenoh recorder feed the same :class:`HistoryBuilder` with the same message stream, so a run's
``history_sha256`` is a property of what the nodes actually did, whichever transport carried it. The digest covers
the physical and informational history (positions, target truth, estimates and covariances, every link decision,
N_b[k], N_j[k]); node events such as rejected garbage are kept beside it but not hashed.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from commnav_swarm import metrics
from commnav_swarm.environment import Environment
from commnav_swarm.model.channel import BASE_NODE as BASE_CODE
from commnav_swarm.protocol import events
from commnav_swarm.protocol.keys import RECORDER, WORLD
from commnav_swarm.protocol.messages import (
    Estimate,
    Inbox,
    LinkBatch,
    LinkDecision,
    MapEstimate,
    Measurement,
    Message,
    NodeEvent,
    Outbox,
    RobotReport,
    Tick,
)
from commnav_swarm.protocol.packets import KINDS, UPLINK_KINDS, node_code
from commnav_swarm.summary import Final, OperatingPoint, Packets, SafeDisc, Summary, UplinkMargin, Uplinks


@dataclass
class History:
    """Arrays over steps k = 0..K−1 (positions over 0..K) for N robots; NaN where nothing was known."""

    env: Environment
    t_s: np.ndarray  # (K,)
    target_m: np.ndarray  # (K, 2) true x[k]
    positions_m: np.ndarray  # (K+1, N, 2) q_j[k]
    alive: np.ndarray  # (K, N) robot in the world's roster at step k
    estimate_m: np.ndarray  # (K, 2) base x̂[k|k]
    covariance_m2: np.ndarray  # (K, 2, 2)
    connected: np.ndarray  # (K, N) N_b[k]
    controlled: np.ndarray  # (K, N) moved by a navigation function (not random search)
    shielded: np.ndarray  # (K, N) the safety shield shortened the robot's step
    neighbours: np.ndarray  # (K, N, N) N_j[k]: row j holds robot j's neighbours
    local_estimate_m: np.ndarray  # (K, N, 2) decentralized x̂_j[k|k]
    links: dict[str, np.ndarray]  # one row per decision: step, src, dst, kind, mean_snr_db, snr_db, delivered
    events: list[NodeEvent] = field(default_factory=list)
    rejected_recorded: dict[str, int] = field(default_factory=dict)  # reason → inputs the recorder filed as rejected
    maps: list[MapEstimate] = field(default_factory=list)  # learned knowledge: the base's maps, by version
    realtime: bool = False  # the ticks carried the wall clock (the real-time clock ran the run)
    # Noise receiver: per measurement that reached the base noisy, the SNR it was received at and z_rx − z_sent.
    comm_noise_snr_db: np.ndarray = field(default_factory=lambda: np.zeros(0))
    comm_noise_error_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    envelopes: int = 0  # outboxes, inboxes and reports of the complete steps: the messages with a step deadline

    @property
    def steps(self) -> int:
        return int(self.t_s.size)

    @property
    def robots(self) -> int:
        return int(self.positions_m.shape[1])

    def hashed_arrays(self) -> dict[str, np.ndarray]:
        """The canonical content of the history, as named arrays."""
        arrays = {
            "t_s": self.t_s,
            "target_m": self.target_m,
            "positions_m": self.positions_m,
            "alive": self.alive,
            "estimate_m": self.estimate_m,
            "covariance_m2": self.covariance_m2,
            "connected": self.connected,
            "controlled": self.controlled,
            "shielded": self.shielded,
            "neighbours": self.neighbours,
            "local_estimate_m": self.local_estimate_m,
        }
        arrays.update({f"links.{k}": v for k, v in self.links.items()})
        return arrays

    def digest(self) -> str:
        """SHA-256 over every hashed array (name, dtype, shape, little-endian bytes) in name order."""
        h = hashlib.sha256()
        for name, a in sorted(self.hashed_arrays().items()):
            arr = np.ascontiguousarray(a)
            arr = arr.astype(arr.dtype.newbyteorder("<"), copy=False)
            h.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
            h.update(arr.tobytes())
        return h.hexdigest()

    def late_envelopes(self) -> int:
        """How many envelopes arrived after their step's deadline, from the nodes' ``late`` events and the world's
        ``timing`` events (the lockstep clock has no deadlines; a recording of an earlier version may hold ``late``
        events of plain text, which are not counted)."""
        late = 0
        for e in self.events:
            if e.sender != e.node:
                continue
            if (node_late := e.detail_as(events.Late)) is not None:
                late += len(node_late.lateness_s)
            elif (timing := e.detail_as(events.Timing)) is not None:
                late += len(timing.late_reports_s)
        return late

    def uplink_mean_snr_db(self) -> np.ndarray:
        """(K, N): γ̄_b(q_j[k]), the true channel's mean SNR to the base (Eq. 10, no multipath) at the position
        robot j sent its uplink of step k from; NaN where it was not alive. Computed from the positions, so it
        is the same whichever transport carried the run (and needs no link decision)."""
        q = self.positions_m[: self.steps]
        out = np.full(q.shape[:2], np.nan)
        live = self.alive & ~np.isnan(q[..., 0])
        if live.any():
            out[live] = self.env.channel.base_mean_snr_db(q[live])
        return out

    def uplink_delivered(self) -> np.ndarray:
        """(K, N): robot j's uplink reached the base at step k."""
        return self._uplinks(delivered_only=True)

    def uplink_sent(self) -> np.ndarray:
        """(K, N): robot j's uplink of step k reached the channel in time to be decided on (delivered or dropped)."""
        return self._uplinks(delivered_only=False)

    def _uplinks(self, delivered_only: bool) -> np.ndarray:
        out = np.zeros((self.steps, self.robots), dtype=bool)
        lk = self.links
        sel = np.isin(lk["kind"], [KINDS.index(k) for k in UPLINK_KINDS]) & (lk["dst"] == BASE_CODE)
        if delivered_only:
            sel &= lk["delivered"]
        out[lk["step"][sel], lk["src"][sel]] = True
        return out


class HistoryBuilder:
    """Collects the messages of a run (in any order) and assembles the History."""

    def __init__(self, env: Environment) -> None:
        self.env = env
        self.n = len(env.scenario.robots)
        self.ticks: dict[int, Tick] = {}
        self.estimates: dict[int, Estimate] = {}
        self.reports: dict[tuple[int, int], RobotReport] = {}
        self.links: list[LinkDecision] = []
        self.events: list[NodeEvent] = []
        self.rejected_recorded: dict[str, int] = {}
        self.maps: dict[int, MapEstimate] = {}
        self.envelopes: dict[int, int] = {}  # step → outboxes, inboxes and reports seen
        self.sent_z: dict[tuple[int, int], tuple[float, float]] = {}  # (step, robot) → z_j as the robot sent it
        self.noisy_z: dict[tuple[int, int], tuple[tuple[float, float], float]] = {}  # … as received, and its SNR

    def observe_rejected(self, reason: str) -> None:
        """Count one input the recorder filed under ``/_rejected`` (by its reason)."""
        self.rejected_recorded[reason] = self.rejected_recorded.get(reason, 0) + 1

    def observe(self, key: str, msg: Message) -> None:
        """Take one message (the key is not needed: every message says what it is)."""
        if isinstance(msg, Tick):
            self.ticks[msg.step] = msg
        elif isinstance(msg, LinkBatch):
            self.links.extend(msg.decisions)
        elif isinstance(msg, Estimate):
            self.estimates[msg.step] = msg
        elif isinstance(msg, RobotReport):
            self.reports[(msg.step, msg.robot)] = msg
        elif isinstance(msg, NodeEvent):
            self.events.append(msg)
        elif isinstance(msg, MapEstimate):
            self.maps[msg.version] = msg
        if isinstance(msg, Outbox | Inbox | RobotReport):
            self.envelopes[msg.step] = self.envelopes.get(msg.step, 0) + 1
        if isinstance(msg, Outbox | Inbox):
            for a in msg.packets:
                if not isinstance(a.msg, Measurement):
                    continue
                if isinstance(msg, Outbox):
                    self.sent_z[(msg.step, a.msg.robot)] = a.msg.z_m
                elif a.snr_db is not None and self.env.channel.receiver.noise_variance_m2(a.snr_db) > 0.0:
                    self.noisy_z[(msg.step, a.msg.robot)] = (a.msg.z_m, a.snr_db)

    def complete_steps(self) -> int:
        """How many steps 0..K−1 closed: ticks from 0 without a gap, the last one only if the world announced the
        end of the run or every robot of its roster reported. An interrupted run, or a recovered file, ends on the
        last complete step instead of one whose reports were cut off."""
        K = 0
        while K in self.ticks:
            K += 1
        if K == 0:
            return 0
        ended = any(e.event == events.EventKind.RUN_COMPLETE and e.sender == WORLD and e.step >= K for e in self.events)
        last = self.ticks[K - 1]
        if ended or all((K - 1, j) in self.reports for j in last.robots):
            return K
        return K - 1

    def finish(self) -> History:
        K = self.complete_steps()
        n = self.n
        nan2 = np.full((K, 2), np.nan)
        t_s = np.full(K, np.nan)
        target = nan2.copy()
        positions = np.full((K + 1, n, 2), np.nan)
        alive = np.zeros((K, n), dtype=bool)
        estimate = nan2.copy()
        cov = np.full((K, 2, 2), np.nan)
        connected = np.zeros((K, n), dtype=bool)
        controlled = np.zeros((K, n), dtype=bool)
        shielded = np.zeros((K, n), dtype=bool)
        neighbours = np.zeros((K, n, n), dtype=bool)
        local = np.full((K, n, 2), np.nan)
        for k, t in self.ticks.items():
            if k >= K:
                continue
            t_s[k] = t.t_s
            target[k] = t.target_m
            for j, p in zip(t.robots, t.positions_m, strict=True):
                positions[k, j] = p
                alive[k, j] = True
        for k, e in self.estimates.items():
            if k < K:
                estimate[k] = e.estimate_m
                cov[k] = e.covariance_m2
                connected[k, list(e.connected)] = True
        for (k, j), r in self.reports.items():
            if k < K:
                positions[k + 1, j] = r.position_m
                controlled[k, j] = r.controlled
                shielded[k, j] = r.shielded
                neighbours[k, j, list(r.neighbours)] = True
                if r.estimate_m is not None:
                    local[k, j] = r.estimate_m
        return History(
            env=self.env,
            t_s=t_s,
            target_m=target,
            positions_m=positions,
            alive=alive,
            estimate_m=estimate,
            covariance_m2=cov,
            connected=connected,
            controlled=controlled,
            shielded=shielded,
            neighbours=neighbours,
            local_estimate_m=local,
            links=_link_arrays([d for d in self.links if d.step < K]),
            events=list(self.events),
            rejected_recorded=dict(self.rejected_recorded),
            maps=[m for _, m in sorted(self.maps.items()) if m.step < max(K, 1)],
            realtime=any(t.wall_time_s is not None for t in self.ticks.values()),
            envelopes=sum(n for k, n in self.envelopes.items() if k < K),
            **self._comm_noise(K),
        )

    def _comm_noise(self, K: int) -> dict[str, np.ndarray]:
        pairs = [
            (snr, np.subtract(z, self.sent_z[key]))
            for key, (z, snr) in sorted(self.noisy_z.items())
            if key[0] < K and key in self.sent_z
        ]
        return {
            "comm_noise_snr_db": np.array([p[0] for p in pairs], dtype=float),
            "comm_noise_error_m": np.array([p[1] for p in pairs], dtype=float).reshape(-1, 2),
        }


def _link_arrays(decisions: list[LinkDecision]) -> dict[str, np.ndarray]:
    rows = sorted(
        (
            d.step,
            KINDS.index(d.kind),
            node_code(d.src),
            node_code(d.dst),
            d.mean_snr_db,
            d.snr_db,
            d.delivered,
        )
        for d in decisions
    )
    cols = list(zip(*rows, strict=True)) if rows else [[]] * 7
    return {
        "step": np.array(cols[0], dtype=np.int64),
        "kind": np.array(cols[1], dtype=np.int64),
        "src": np.array(cols[2], dtype=np.int64),
        "dst": np.array(cols[3], dtype=np.int64),
        "mean_snr_db": np.array(cols[4], dtype=np.float64),
        "snr_db": np.array(cols[5], dtype=np.float64),
        "delivered": np.array(cols[6], dtype=bool),
    }


def summary(h: History) -> Summary:
    """The run's summary (the object of ``commnav sim --json``); every figure is defined in
    :mod:`commnav_swarm.metrics`."""
    s = h.env.scenario
    K = h.steps
    r_s = s.sensing.sweet_spot_radius_m
    final_q = h.positions_m[K] if K else h.positions_m[0]
    final_x = h.target_m[K - 1] if K else np.asarray(s.target.position_m)
    errors = metrics.sweet_spot_errors_m(h.positions_m[1:], h.target_m, r_s)  # (K, N)
    final_error = errors[K - 1] if K else metrics.sweet_spot_errors_m(h.positions_m[:1], final_x[None], r_s)[0]
    sent, delivered = h.uplink_sent(), h.uplink_delivered()
    # N_b[k], the base's own list: the uplinks it fused in its step. In lockstep every delivered uplink is fused;
    # in real time one delivered after the base's deadline is not, and the base planned without that robot.
    whole, alive_only = metrics.connected_fractions(h.connected, h.alive)
    disc = h.env.disc
    clearance = metrics.min_clearance_m(
        h.positions_m, h.env.robot_radii_m, h.env.obstacle_centers_m, h.env.obstacle_radii_m, s.workspace.radius_m
    )
    disc_margin = metrics.min_disc_margin_m(h.positions_m, h.env.robot_radii_m, disc.center_m, disc.radius_m)
    searching = (~h.controlled & h.alive).sum(axis=0) if s.mode == "centralized" else np.zeros(h.robots, int)
    lost_events = [e for e in h.events if e.event == events.EventKind.ROBOT_LOST and e.sender == WORLD]
    lost = sorted({int(e.node) for e in lost_events if e.node.isdigit()})
    map_rmse = [rmse for _, rmse in map_errors_db(h, every=False)]
    margin = metrics.uplink_margin_db(h.uplink_mean_snr_db(), s.channel.base_threshold_db)
    late = h.late_envelopes() if h.realtime else None
    return Summary(
        scenario=s.name,
        mode=s.mode,
        seed=s.seed,
        steps=K,
        robots=h.robots,
        sweet_spot_radius_m=r_s,
        final=Final(
            sweet_spot_error_m=_floats(final_error),
            positions_m=[_floats(p) for p in final_q],
            target_m=_floats(final_x),
            estimate_m=_floats(h.estimate_m[K - 1]) if K else None,
        ),
        steps_planned=s.steps,
        connected_fraction=_floats(whole),
        connected_fraction_alive=_floats(alive_only),
        min_clearance_m=clearance,
        min_disc_margin_m=disc_margin,
        uplink_margin_db=UplinkMargin(**margin),
        operating_point=OperatingPoint(**metrics.operating_point(margin["median"])),
        rmse_m=metrics.estimation_rmse_m(h.estimate_m, h.target_m),
        convergence_step=metrics.convergence_step(errors, r_s),
        time_avg_sweet_spot_error_m=metrics.time_averaged_error_m(errors),
        random_search_steps=[int(n) for n in searching],
        shield_activations=[int(n) for n in h.shielded.sum(axis=0)],
        safe_disc=SafeDisc(
            center_m=list(disc.center_m),
            radius_m=disc.radius_m,
            holds_sweet_spot_ring=h.env.holds_sweet_spot_ring,
        ),
        packets=Packets(sent=int(h.links["delivered"].size), delivered=int(h.links["delivered"].sum())),
        map_rmse_db_start=map_rmse[0],
        map_rmse_db=map_rmse[-1],
        late_fraction=metrics.late_fraction(late, h.envelopes) if late is not None else None,
        missed_uplinks=[int(n) for n in metrics.missed_uplinks(h.alive, sent)],
        uplinks=Uplinks(**metrics.uplink_fates(h.alive, sent, delivered)),
        late_envelopes=late,
        lost_robots=lost,
        rejected=rejected_inputs(h.events, h.rejected_recorded),
        history_sha256=h.digest(),
    )


def believed_maps(h: History, every: bool = True) -> list[tuple[int, np.ndarray]]:
    """(step, believed map (n, n) [dB]) of every map the base held: the run's fixed map at step 0, or the learned
    map of the start and of every refit the base published (``every=False``: the first and the last only)."""
    env = h.env
    if env.prior_map is None or not h.maps:
        return [(0, env.belief_map_db)]
    from commnav_swarm.belief import learned_belief

    chosen = h.maps if every or len(h.maps) < 3 else [h.maps[0], h.maps[-1]]
    knowledge = env.knowledge
    return [
        (m.step, env.belief_map_db if m.version == 0 else learned_belief(knowledge, m).learned.maps_db[0])
        for m in chosen
    ]


def map_errors_db(h: History, every: bool = True) -> list[tuple[int, float]]:
    """(step, RMSE of the believed map against the true map over the workspace [dB]) for :func:`believed_maps`."""
    env = h.env
    return [
        (k, metrics.map_rmse_db(m, env.channel.true_map_db(), env.workspace_cells)) for k, m in believed_maps(h, every)
    ]


def rejected_inputs(node_events: list[NodeEvent], recorded: dict[str, int]) -> dict[str, dict[str, int]]:
    """Node → reason → count of the inputs each node rejected, from the nodes' ``stopped`` events, and under
    ``recorder`` what the recording filed under ``/_rejected``; empty for an in-process run."""
    out: dict[str, dict[str, int]] = {RECORDER: dict(sorted(recorded.items()))} if recorded else {}
    for e in node_events:
        stopped = e.detail_as(events.Stopped) if e.sender == e.node else None
        if stopped is None:
            continue  # a stopped event is checked at the edge; a malformed detail is not a count
        clean = {reason: n for reason, n in stopped.rejected.items() if n > 0}
        if clean and e.node != RECORDER:
            out[e.node] = clean
    return dict(sorted(out.items()))


def _floats(a: np.ndarray) -> list[float | None]:
    return [None if np.isnan(v) else float(v) for v in np.asarray(a, dtype=float).ravel()]
