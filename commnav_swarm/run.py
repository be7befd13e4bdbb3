"""One finished run as a Python value: its scenario, its summary and its history as NumPy arrays.

:func:`commnav_swarm.simulate`, :func:`commnav_swarm.swarm` and :func:`commnav_swarm.load` all return a
:class:`Run`. Whichever way it was obtained, the summary is computed from the history by the same function
(:func:`commnav_swarm.history.summary`), so a lockstep swarm, the in-process run with the same scenario and seed,
and either one's recording read back agree on ``summary.history_sha256`` and on every array.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from commnav_swarm import metrics
from commnav_swarm.errors import CommnavError, DataError, MissingExtra
from commnav_swarm.history import BASE_CODE, KINDS, UPLINK_KINDS, History, summary
from commnav_swarm.paths import output_dir, output_file, write_atomically
from commnav_swarm.scenario import Scenario
from commnav_swarm.summary import Summary

if TYPE_CHECKING:
    import pandas


@dataclass(frozen=True, eq=False, repr=False)
class Run:
    """A finished run (frozen; its arrays are read-only).

    * ``scenario`` — the validated :class:`~commnav_swarm.scenario.Scenario` that ran (every option applied);
    * ``summary`` — a :class:`~commnav_swarm.summary.Summary`, the object ``commnav sim --json`` prints (fields
      documented there and in the README);
    * ``history`` — a :class:`~commnav_swarm.history.History`, for K completed steps and N robots:

      - ``t_s`` (K,): run time of step k [s];
      - ``positions_m`` (K+1, N, 2): q_j[k], where each robot was at tick k; row K is after the last step [m];
      - ``target_m`` (K, 2): the target's true position x[k] [m];
      - ``estimate_m`` (K, 2): the base's estimate x̂[k|k] [m]; ``covariance_m2`` (K, 2, 2) its covariance [m²];
      - ``alive`` (K, N) bool: robot j was in the world's roster at step k;
      - ``connected`` (K, N) bool: N_b[k], the base heard robot j at step k;
      - ``controlled`` (K, N) bool: robot j moved by the navigation function (not random search);
      - ``shielded`` (K, N) bool: the safety shield shortened robot j's step (its activations);
      - ``neighbours`` (K, N, N) bool: N_j[k], row j holds the robots robot j heard;
      - ``local_estimate_m`` (K, N, 2): decentralized, robot j's own estimate (NaN when centralized) [m];
      - ``links``: a dict of (P,) arrays, one entry per packet decision: ``step``, ``kind`` (an index into
        ``commnav_swarm.history.KINDS``), ``src`` and ``dst`` (robot index, −1 the base), ``mean_snr_db`` and
        ``snr_db`` [dB], ``delivered`` (bool).

      NaN where nothing was known (a lost robot's positions).
    * ``source`` — the MCAP recording the run was read from or written to, if any;
    * ``failures`` — what a swarm run reported although it completed (a robot lost …); empty otherwise.

    Two runs are the same run when their ``summary.history_sha256`` agree (the digest of :meth:`arrays`).
    """

    scenario: Scenario
    summary: Summary
    history: History
    source: Path | None = None
    failures: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for array in self.history.hashed_arrays().values():
            array.flags.writeable = False

    @classmethod
    def of(cls, history: History, source: Path | None = None, failures: tuple[str, ...] = ()) -> Run:
        """The Run of a history (its summary computed here)."""
        return cls(history.env.scenario, summary(history), history, source, tuple(failures))

    def __repr__(self) -> str:
        s = self.summary
        where = f", source={str(self.source)!r}" if self.source else ""
        return (
            f"Run(scenario={s.scenario!r}, mode={s.mode!r}, seed={s.seed}, steps={s.steps}, "
            f"robots={s.robots}, history_sha256={s.history_sha256[:12]!r}…{where})"
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array the digest covers, by name (``positions_m``, ``links.snr_db``, …)."""
        return self.history.hashed_arrays()

    def to_dataframe(self) -> pandas.DataFrame:
        """The history in long format: one row per step × robot (needs pandas: the ``[analysis]`` extra).

        Columns: ``step``, ``t_s`` [s], ``robot``, ``alive``; ``x_m``, ``y_m`` — where the robot ended step k
        (q_j[k+1], the position the summary's sweet-spot errors are measured at) [m]; ``target_x_m``,
        ``target_y_m``, ``estimate_x_m``, ``estimate_y_m`` [m]; ``sweet_spot_error_m`` — | ‖q_j[k+1] − x[k]‖ − r_s |
        [m]; ``connected``, ``uplink_delivered``; ``uplink_snr_db`` — the instantaneous SNR of the robot's uplink
        packet to the base at step k (NaN if it sent none) [dB]; ``controlled``, ``shielded``.
        """
        try:
            import pandas
        except ImportError as exc:
            raise MissingExtra("Run.to_dataframe needs pandas: pip install 'commnav-swarm[analysis]'") from exc
        h = self.history
        K, N = h.steps, h.robots
        after = h.positions_m[1:]
        errors = metrics.sweet_spot_errors_m(after, h.target_m, self.scenario.sensing.sweet_spot_radius_m)
        per_step = lambda a: np.repeat(a, N)  # noqa: E731 - a (K,) column on every robot's row
        columns = {
            "step": per_step(np.arange(K)),
            "t_s": per_step(h.t_s),
            "robot": np.tile(np.arange(N), K),
            "alive": h.alive.ravel(),
            "x_m": after[..., 0].ravel(),
            "y_m": after[..., 1].ravel(),
            "target_x_m": per_step(h.target_m[:, 0]),
            "target_y_m": per_step(h.target_m[:, 1]),
            "estimate_x_m": per_step(h.estimate_m[:, 0]),
            "estimate_y_m": per_step(h.estimate_m[:, 1]),
            "sweet_spot_error_m": errors.ravel(),
            "connected": h.connected.ravel(),
            "uplink_delivered": h.uplink_delivered().ravel(),
            "uplink_snr_db": uplink_snr_db(h).ravel(),
            "controlled": h.controlled.ravel(),
            "shielded": h.shielded.ravel(),
        }
        return pandas.DataFrame(columns)

    def report(self, out_dir: str | Path) -> dict[str, Any]:
        """Write what ``commnav report`` writes (the figures and ``summary.json``) into ``out_dir``; return the
        summary written (this run's summary plus the dropped packets per robot and link)."""
        from commnav_swarm.recording.report import write_report

        return write_report(self.history, output_dir(Path(out_dir), "--out"))

    def record(self, path: str | Path) -> Path:
        """Write this run as an MCAP file at ``path`` (a new file) such that :func:`commnav_swarm.load` of it
        equals this run; returns the path.

        A run that has a recording (``source``: a swarm run, a loaded file, ``simulate(record=…)``) copies it. An
        in-process run without one is simulated again with recording on — the simulator is deterministic, so the
        file holds this very history (checked: a different digest raises DataError and removes the file).
        """
        path = output_file(Path(path), "--record")
        if self.source is not None and self.source.is_file():
            with open(self.source, "rb") as src:  # a full disk: one line, no partial copy
                write_atomically(path, lambda f: shutil.copyfileobj(src, f), binary=True, label="--record")
            return path
        from commnav_swarm import sim

        again = summary(sim.run(self.scenario, self.history.env, record=path)).history_sha256
        if again != self.summary.history_sha256:
            path.unlink(missing_ok=True)
            raise DataError(f"record {path}: the scenario no longer reproduces this run (digest {again[:12]}…)")
        return path


def uplink_snr_db(h: History) -> np.ndarray:
    """(K, N): the instantaneous SNR of robot j's uplink packet to the base at step k [dB]; NaN if none was sent."""
    out = np.full((h.steps, h.robots), np.nan)
    lk = h.links
    up = np.isin(lk["kind"], [KINDS.index(k) for k in UPLINK_KINDS]) & (lk["dst"] == BASE_CODE)
    out[lk["step"][up], lk["src"][up]] = lk["snr_db"][up]
    return out


class RunFailed(CommnavError):
    """A swarm run that did not complete (a core node died, the recording is incomplete …) (exit code 1).

    ``failures`` lists what went wrong, one line each; ``run`` is what the recording holds of the steps that did
    complete, if it could be read (else None); ``record`` is where the recording is.
    """

    exit_code = 1

    def __init__(self, failures: list[str], run: Run | None = None, record: Path | None = None) -> None:
        super().__init__("the swarm run failed: " + "; ".join(failures or ["no reason given"]))
        self.failures = list(failures)
        self.run = run
        self.record = record


class RunInterrupted(KeyboardInterrupt):
    """A swarm run stopped by Ctrl-C (SIGINT) or SIGTERM after every child was stopped and the recording finished.

    A KeyboardInterrupt, so a notebook cell or a script stops as it would on any interrupt; ``run`` holds the steps
    that completed (or None if the recording could not be read), ``failures`` what else was reported, ``record``
    where the recording is.
    """

    exit_code = 130

    def __init__(self, failures: list[str], run: Run | None = None, record: Path | None = None) -> None:
        super().__init__("interrupted")
        self.failures = list(failures)
        self.run = run
        self.record = record
