"""The full history of a run, assembled from the messages the nodes published, its digest and its summary.

The simulator and the Zenoh recorder feed the same :class:`HistoryBuilder` with the same message stream, so a run's
``history_sha256`` is a property of what the nodes actually did, whichever transport carried it. The digest covers
the physical and informational history (positions, target truth, estimates and covariances, every link decision,
N_b[k], N_j[k]); node events such as rejected garbage are kept beside it but not hashed.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from commnav_swarm.environment import Environment
from commnav_swarm.keys import BASE, WORLD, node_robot
from commnav_swarm.messages import Estimate, LinkBatch, LinkDecision, Message, NodeEvent, RobotReport, Tick
from commnav_swarm.model.channel import BASE_NODE as BASE_CODE
from commnav_swarm.model.workspace import clearances_m

KINDS = ("meas", "info", "ctrl", "beacon")
UPLINK_KINDS = ("meas", "info")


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
    neighbours: np.ndarray  # (K, N, N) N_j[k]: row j holds robot j's neighbours
    local_estimate_m: np.ndarray  # (K, N, 2) decentralized x̂_j[k|k]
    links: dict[str, np.ndarray]  # one row per decision: step, src, dst, kind, mean_snr_db, snr_db, delivered
    events: list[NodeEvent] = field(default_factory=list)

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

    def uplink_delivered(self) -> np.ndarray:
        """(K, N): robot j's uplink reached the base at step k."""
        out = np.zeros((self.steps, self.robots), dtype=bool)
        lk = self.links
        up = np.isin(lk["kind"], [KINDS.index(k) for k in UPLINK_KINDS]) & (lk["dst"] == BASE_CODE)
        sel = up & lk["delivered"]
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

    def finish(self) -> History:
        K = (max(self.ticks) + 1) if self.ticks else 0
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
        neighbours = np.zeros((K, n, n), dtype=bool)
        local = np.full((K, n, 2), np.nan)
        for k, t in self.ticks.items():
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
            neighbours=neighbours,
            local_estimate_m=local,
            links=_link_arrays([d for d in self.links if d.step < K]),
            events=list(self.events),
        )


def _node_code(node: str) -> int:
    robot = node_robot(node)
    return BASE_CODE if node == BASE or robot is None else robot


def _link_arrays(decisions: list[LinkDecision]) -> dict[str, np.ndarray]:
    rows = sorted(
        (
            d.step,
            KINDS.index(d.kind),
            _node_code(d.src),
            _node_code(d.dst),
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


def summary(h: History) -> dict[str, Any]:
    """The run's JSON summary (the keys of ``commnav sim --json``)."""
    s = h.env.scenario
    K = h.steps
    r_s = s.sensing.sweet_spot_radius_m
    final_q = h.positions_m[K] if K else h.positions_m[0]
    final_x = h.target_m[K - 1] if K else np.asarray(s.target.position_m)
    sweet = np.abs(np.linalg.norm(final_q - final_x, axis=1) - r_s)
    up = h.uplink_delivered()
    alive_steps = np.maximum(h.alive.sum(axis=0), 1)
    second = slice(K // 2, K)
    err = np.linalg.norm(h.estimate_m[second] - h.target_m[second], axis=1)
    radii = h.env.robot_radii_m
    clearance = np.inf
    for k in range(K + 1):
        ok = ~np.isnan(h.positions_m[k, :, 0])
        if ok.any():
            clearance = min(
                clearance,
                clearances_m(
                    h.positions_m[k, ok],
                    radii[ok],
                    h.env.obstacle_centers_m,
                    h.env.obstacle_radii_m,
                    s.workspace.radius_m,
                ),
            )
    lost = sorted({int(e.node) for e in h.events if e.event == "robot_lost" and e.sender == WORLD and e.node.isdigit()})
    return {
        "scenario": s.name,
        "mode": s.mode,
        "seed": s.seed,
        "steps": K,
        "robots": h.robots,
        "sweet_spot_radius_m": r_s,
        "final": {
            "sweet_spot_error_m": _floats(sweet),
            "positions_m": [_floats(p) for p in final_q],
            "target_m": _floats(final_x),
            "estimate_m": _floats(h.estimate_m[K - 1]) if K else None,
        },
        "connected_fraction": _floats(up.sum(axis=0) / alive_steps),
        "min_clearance_m": _finite(clearance),
        "rmse_m": _finite(np.sqrt(np.nanmean(err**2))) if err.size and not np.isnan(err).all() else None,
        "safe_disc": {"center_m": list(h.env.disc.center_m), "radius_m": h.env.disc.radius_m},
        "packets": {"sent": int(h.links["delivered"].size), "delivered": int(h.links["delivered"].sum())},
        "lost_robots": lost,
        "history_sha256": h.digest(),
    }


def _finite(x: float) -> float | None:
    """A JSON-safe number: None where nothing was measured (an empty run has no clearance or error)."""
    return float(x) if np.isfinite(x) else None


def _floats(a: np.ndarray) -> list[float | None]:
    return [None if np.isnan(v) else float(v) for v in np.asarray(a, dtype=float).ravel()]
