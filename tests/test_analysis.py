"""Reports, sweeps and the paper's figures: files a researcher can use, deterministic, resumable, honest."""

from __future__ import annotations

import csv
import json
import re
import signal
import struct
import subprocess
from pathlib import Path

import msgspec
import pytest

from commnav_swarm import history, sim
from commnav_swarm.analysis import claims, paper, stats
from commnav_swarm.analysis.sweep import run_seed
from commnav_swarm.presets import OPERATING_POINTS
from commnav_swarm.recording.report import FIGURES, write_report
from tests.conftest import SUMMARY_KEYS, prepared
from tests.integration.swarm import wait_until

ROOT = Path(__file__).resolve().parents[1]

CSV_COLUMNS = ["scenario", "mode", "run", "seed", "robot", "connected_fraction", "final_sweet_spot_error_m"]
RUN_COLUMNS = ["scenario", "mode", "run", "seed", "rmse_m", "convergence_step", "time_avg_sweet_spot_error_m"]


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG file; fails the test if the file is not a PNG."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", f"{path.name} is not a PNG"
    return struct.unpack(">II", data[16:24])


def commnav(*args: str, timeout_s: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["commnav", *args], capture_output=True, text=True, timeout=timeout_s)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_report_of_a_recording_and_of_the_in_process_history_agree(tmp_path: Path) -> None:
    scn, env = prepared("fig4", "steps=120")
    history = sim.run(scn, env, record=tmp_path / "run.mcap")
    from_history = write_report(history, tmp_path / "from_history")
    proc = commnav("report", str(tmp_path / "run.mcap"), "--out", str(tmp_path / "from_mcap"))
    assert proc.returncode == 0, proc.stderr
    from_mcap = json.loads((tmp_path / "from_mcap" / "summary.json").read_text())
    assert from_mcap == json.loads(json.dumps(from_history))
    assert from_mcap.keys() >= SUMMARY_KEYS
    drops = from_mcap["dropped_packets"]
    assert set(drops) == {str(j) for j in range(4)}
    dropped_uplinks = sum(n for robot in drops.values() for link, n in robot.items() if link.endswith("->base"))
    assert dropped_uplinks == sum(round((1 - c) * 120) for c in from_mcap["connected_fraction"])
    for name in FIGURES:
        width, height = png_size(tmp_path / "from_mcap" / name)
        assert width >= 600 and height >= 300, (name, width, height)
    assert not (tmp_path / "from_mcap" / "map_rmse.png").exists()  # a fixed map: its RMSE is one number


def test_figures_share_one_time_axis_fit_their_panels_and_their_data() -> None:
    from commnav_swarm.recording import report

    learned = sim.run(*prepared("fig3", "steps=30", "channel.knowledge=learned", "channel.learning.update_every=10"))
    fixed = sim.run(*prepared("fig3", "steps=30"))
    for plot in (report.plot_map_rmse, report.plot_connectivity, report.plot_tracking):
        labels = {ax.get_xlabel() for ax in plot(learned).axes if ax.get_xlabel()}
        assert labels == {report.TIME_AXIS}, plot.__name__  # the same axis, seconds, in every time plot
    for h, panels in ((fixed, 2), (learned, 4)):  # true + believed (+ learned + σ): as wide as its panels
        fig = report.plot_learned_maps(h)
        images = [ax for ax in fig.axes if ax.get_images()]
        assert len(images) == panels and fig.get_size_inches()[0] <= 5.2 * panels + 1.0
    one = history.summary(fixed)
    connected = {
        k: [msgspec.structs.replace(one, connected_fraction=[0.95 + 0.01 * r, 0.97]) for r in range(3)]
        for k in ("0", "16")
    }
    low, high = paper.k_sweep_figure(connected, "Fig. 6").axes[0].get_ylim()
    assert 80 <= low <= 94 and high <= 101  # fitted to 94–99 %, not 0–100 %


def test_report_refuses_a_file_that_is_not_a_recording(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"not an mcap file at all")
    proc = commnav("report", str(bogus), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2 and "not an MCAP file" in proc.stderr and "Traceback" not in proc.stderr
    damaged = tmp_path / "damaged.mcap"  # an MCAP's start, then garbage: a file, but no readable recording
    damaged.write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 10)
    proc = commnav("report", str(damaged), "--out", str(tmp_path / "out"))
    assert proc.returncode == 1 and "cannot report" in proc.stderr and "Traceback" not in proc.stderr


SWEEP = ["sweep", "--scenario", "fig4", "--vary", "channel.rician_k=0,16", "--runs", "3", "--steps", "60"]


# A valid field value whose run cannot start: a 28 m sweet-spot ring does not fit in the safe disc (a failure found
# when the run builds its maps, not when the sweep checks its values).
RING = "sensing.sweet_spot_radius_m"


def test_sweep_is_deterministic_tidy_and_reports_failing_runs(tmp_path: Path) -> None:
    a = commnav(*SWEEP, "--vary", f"{RING}=10,28", "--jobs", "2", "--out", str(tmp_path / "a"))
    b = commnav(*SWEEP, "--vary", f"{RING}=10,28", "--jobs", "1", "--out", str(tmp_path / "b"))
    assert a.returncode == 3 and b.returncode == 3  # finished, with failed runs reported
    assert f"{RING}=28" in a.stderr and "sweet-spot ring" in a.stderr
    rows = read_csv(tmp_path / "a" / "results.csv")
    assert rows == read_csv(tmp_path / "b" / "results.csv")  # same seeds, same results, whatever the parallelism
    assert set(CSV_COLUMNS) | {"channel.rician_k", RING} <= rows[0].keys()
    assert "rmse_m" not in rows[0]  # a run-level figure: in runs.csv, not repeated on every robot's row
    assert len(rows) == 2 * 3 * 4  # K values × runs × robots (the r_s = 28 runs failed)
    runs = read_csv(tmp_path / "a" / "runs.csv")
    assert len(runs) == 2 * 3 and set(RUN_COLUMNS) | {"channel.rician_k", RING} <= runs[0].keys()
    failures = read_csv(tmp_path / "a" / "failures.csv")
    assert len(failures) == 2 * 3 and {f[RING] for f in failures} == {"28"}
    assert all("sweet-spot ring" in f["error"] for f in failures)
    assert {r["seed"] for r in rows if r["run"] == "1"} == {rows[4]["seed"]}  # one seed per run index
    png_size(tmp_path / "a" / "sweep.png")


def t_interval(values: list[float]) -> tuple[float, float, float]:
    """Mean and 95 % Student-t interval, computed here from the definition (not with the package's helper)."""
    from scipy import stats

    n = len(values)
    mean = sum(values) / n
    sd = (sum((v - mean) ** 2 for v in values) / (n - 1)) ** 0.5
    half = stats.t.ppf(0.975, n - 1) * sd / n**0.5
    return mean, mean - half, mean + half


def test_a_sweep_ends_with_a_comparison_table_of_its_files(tmp_path: Path) -> None:
    """The table's every number, recomputed from results.csv (per robot) and runs.csv (per run); differences
    paired by seed against --baseline; categories in the order given, by short name."""
    ring_keeper = ROOT / "examples" / "controllers" / "ring_keeper.py"
    out = tmp_path / "ctl"
    sweep = ["sweep", "--scenario", "fig3", "--runs", "3", "--steps", "40", "--out", str(out),
             "--vary", f"controller=nf-no-comm,paper-nf,{ring_keeper}:RingKeeper"]  # fmt: skip
    proc = commnav(*sweep, "--baseline", "paper-nf", "--json")
    assert proc.returncode == 0, proc.stderr
    table = json.loads(proc.stdout)  # stdout is the one JSON object
    robots, runs = read_csv(out / "results.csv"), read_csv(out / "runs.csv")
    assert table["baseline"] == {"key": "controller", "value": "paper-nf"}
    values = [g["values"]["controller"] for g in table["groups"]]
    assert values == ["nf-no-comm", "paper-nf", f"{ring_keeper}:RingKeeper"]  # the order given
    for group, value in zip(table["groups"], values, strict=True):
        mine = [r for r in runs if r["controller"] == value]
        per_run = {
            "connected_fraction_mean": [
                sum(float(r["connected_fraction"]) for r in robots if r["controller"] == value and r["run"] == run) / 4
                for run in ("0", "1", "2")
            ],
            "shield_activations_total": [
                sum(int(r["shield_activations"]) for r in robots if r["controller"] == value and r["run"] == run)
                for run in ("0", "1", "2")
            ],
            "rmse_m": [float(r["rmse_m"]) for r in mine],
            "time_avg_sweet_spot_error_m": [float(r["time_avg_sweet_spot_error_m"]) for r in mine],
        }
        assert per_run["connected_fraction_mean"] == pytest.approx([float(r["connected_fraction_mean"]) for r in mine])
        for metric, figures in per_run.items():
            iv = group["metrics"][metric]
            mean, lo, hi = t_interval(figures)
            lo = max(lo, 0.0)  # every metric here is ≥ 0: its interval is clipped there
            if metric == "connected_fraction_mean":
                hi = min(hi, 1.0)  # and a fraction's stays ≤ 1
            assert [iv["mean"], *iv["ci95"]] == pytest.approx([mean, lo, hi], abs=1e-12), (value, metric)
        assert group["converged_runs"] == sum(r["convergence_step"] != "" for r in mine)
        if value == "paper-nf":
            assert group["vs_baseline"] is None
            continue
        base = {r["seed"]: float(r["rmse_m"]) for r in runs if r["controller"] == "paper-nf"}
        mean, lo, hi = t_interval([float(r["rmse_m"]) - base[r["seed"]] for r in mine])  # paired by seed
        assert [group["vs_baseline"]["rmse_m"]["mean"], *group["vs_baseline"]["rmse_m"]["ci95"]] == pytest.approx(
            [mean, lo, hi], abs=1e-12
        )
    text = commnav(*sweep, "--baseline", "controller=paper-nf")  # every run reused: only the table is computed
    assert text.returncode == 0 and "0 runs computed, 9 reused" in text.stdout
    lines = text.stdout.splitlines()
    assert lines[0].startswith("mean [95 % interval]") and "paired difference" in text.stdout
    assert [line.split()[0] for line in lines[2:5]] == ["nf-no-comm", "paper-nf", "RingKeeper"]  # short names
    bad = commnav(*sweep, "--baseline", "nosuch", "--out", str(tmp_path / "never"))
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        f"commnav: error: --baseline 'nosuch': not a value of --vary controller (expected one of nf-no-comm, "
        f"paper-nf, {ring_keeper}:RingKeeper)"
    ]
    assert not (tmp_path / "never").exists()  # refused before any run


def test_sweep_png_draws_categories_as_points_in_the_given_order() -> None:
    from commnav_swarm.analysis.compare import METRICS
    from commnav_swarm.analysis.sweep import sweep_figure

    runs = [
        {"controller": c, "seed": seed, **{m.column: 0.5 + 0.1 * i + 0.01 * seed for m in METRICS}}
        for i, c in enumerate(["zeta", "pkg.mod:Alpha", "paper-nf"])
        for seed in range(3)
    ]
    fig = sweep_figure(runs, (("controller", ("zeta", "pkg.mod:Alpha", "paper-nf")),))
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == len(METRICS)  # every metric is plotted
    for ax in panels:
        assert [t.get_text() for t in ax.get_xticklabels()] == ["zeta", "Alpha", "paper-nf"]
        (series,) = ax.containers  # one errorbar series: its data line, caps and bars
        line = series.lines[0]
        assert line.get_linestyle() == "None"  # points, not joined by a line
        assert list(line.get_ydata()) == pytest.approx([0.51, 0.61, 0.71])  # each value at its own position


def test_interrupted_sweep_resumes_with_only_the_missing_runs(tmp_path: Path) -> None:
    out = tmp_path / "s"
    sweep = [
        "sweep",
        "--scenario",
        "fig3",
        "--vary",
        "navigation.gain=0.1,0.2,0.3",
        "--runs",
        "4",
        "--steps",
        "150",
        "--jobs",
        "1",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(["commnav", *sweep], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: len(list((out / "runs").glob("*.json"))) >= 3, 120, "three finished runs")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "run again to resume" in err
    saved = len(list((out / "runs").glob("*.json")))
    assert 3 <= saved < 12
    again = commnav(*sweep)
    assert again.returncode == 0, again.stderr
    computed, reused = map(int, re.search(r"(\d+) runs computed, (\d+) reused", again.stdout).groups())
    assert (computed, reused) == (12 - saved, saved)
    assert commnav(*sweep[:-1], str(tmp_path / "fresh")).returncode == 0  # the same sweep, never interrupted
    assert read_csv(out / "results.csv") == read_csv(tmp_path / "fresh" / "results.csv")


@pytest.mark.timeout(900)  # ~180 short runs (both operating points and the extensions): ~2 min on a quiet machine
def test_paper_judges_every_claim_on_paired_seeds_at_both_operating_points(tmp_path: Path) -> None:
    proc = commnav("paper", "--out", str(tmp_path), "--runs", "2", "--steps", "40", "--seed", "3",
                   "--set", "channel.noise_floor_db=0")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    seeds = {int(row["seed"]) for row in csv.DictReader((tmp_path / "runs" / "wide" / "fig3" / "runs.csv").open())}
    assert seeds == {run_seed(3, 0), run_seed(3, 1)}  # --seed is the base seed of the paired runs
    found = json.loads((tmp_path / "claims.json").read_text())
    paper_figures = {str(n) for n in range(3, 10)} | {"ext. learned map"}
    for point in OPERATING_POINTS:  # every claim of the paper at each operating point, with its settled margin
        at = [c for c in found if c["operating_point"] == point]
        assert {c["figure"] for c in at} == paper_figures
        assert all(c["margin_db"]["n"] >= 2 and c["margin_db"]["mean"] is not None for c in at)
    wide = [c["margin_db"]["mean"] for c in found if c["operating_point"] == "wide"]
    constrained = [c["margin_db"]["mean"] for c in found if c["operating_point"] == "constrained"]
    assert min(wide) > max(constrained)  # the two points are what their names say
    assert all(c["verdict"] in ("agrees", "partly", "disagrees") and c["runs"] == 2 and c["claim"] for c in found)
    extension = [c for c in found if c["figure"] == "ext. learned map"]
    assert sorted(c["preset"] for c in extension) == sorted(
        OPERATING_POINTS["wide"][1::2] + OPERATING_POINTS["constrained"][1::2]
    )
    assert all(c["survey_samples"] == [int(n) for n in paper.SURVEY_SAMPLES] for c in extension)
    assert all(c["claim"].startswith("beyond the paper") and c["survey_share_of_cells"] <= 0.05 for c in extension)
    awareness = [c for c in found if c["figure"] == "ext. awareness"]
    assert len(awareness) == 1 and awareness[0]["claim"].startswith("beyond the paper")
    swept = read_csv(tmp_path / "ext_awareness.csv")
    assert {r["controller"] for r in swept} == set(paper.AWARENESS_CONTROLLERS)
    swept_keys = ("seed", "target.trajectory.speed_m_s", "channel.gamma0_db", "channel.rician_k", "controller")
    arms = {tuple(r[k] for k in swept_keys) for r in swept}
    per_seed = len(paper.AWARENESS_SPEEDS_M_S) * len(paper.AWARENESS_GAMMA0_DB) * len(paper.AWARENESS_K)
    assert len(arms) == 2 * per_seed * len(paper.AWARENESS_CONTROLLERS)
    for name in ("ext_learning.png", "ext_learning_constrained.png", "ext_awareness.png", "fig6_constrained.png"):
        assert (tmp_path / name).stat().st_size > 0
    fig8 = [c for c in found if c["figure"] == "8"]
    assert sorted(c["multipath"] for c in fig8) == sorted(2 * ["per_packet", "static_field", "sum_of_sinusoids"])
    for c in fig8:  # judged by degradation, paired by seed, in both modes, connectivity included
        for metric in claims.DEGRADATION_METRICS:
            d = c["measured"][metric]
            assert d["centralized_degradation"]["n"] == d["decentralized_degradation"]["n"] == 2
    readme = (tmp_path / "README.md").read_text()
    assert "--set channel.noise_floor_db=0, --seed 3" in readme
    assert all(f"| Fig. {n} " in readme for n in range(3, 10))
    assert "| wide: verdict (margin) | constrained: verdict (margin) |" in readme and "not in the paper" in readme
    assert len(list((tmp_path / "runs" / "constrained" / "fig3" / "runs").glob("*.json"))) == 2  # resumable
    warning = "only 2 paired seeds per experiment (fewer than 10)"
    assert f"commnav: warning: {warning}" in proc.stderr and warning in readme
    for c in found:  # every verdict names the figures it rests on, and the README prints them
        for key, value in claims.decided_by(c).items():
            assert f"`{key}` = " in readme, (c["figure"], key)
            if isinstance(value, dict) and value["mean"] is not None and "fraction" in key and "minus" not in key:
                assert 0.0 <= value["ci95"][0] <= value["mean"] <= value["ci95"][1] <= 1.0, (key, value)


def test_fraction_intervals_are_clipped_and_small_numbers_keep_their_digits() -> None:
    shares = stats.fraction_interval([1.0, 1.0, 0.9])  # the Student-t interval reaches past 1
    assert shares["ci95"][1] == 1.0 and shares["ci95"][0] < shares["mean"] < 1.0
    assert stats.interval([1.0, 1.0, 0.9])["ci95"][1] > 1.0  # a quantity without bounds is not clipped
    steps = stats.nonnegative_interval([0.0, 0.0, 30.0])  # an error, a step count: never below 0
    assert steps["ci95"][0] == 0.0 and steps["ci95"][1] > 30.0
    millimetres = stats.interval([0.0021, 0.0031, 0.0026])
    assert paper._number(millimetres, digits=2).startswith("0.0026 [")  # not "0.00 [0.00, 0.01]"
    assert re.fullmatch(r"130\.0 \[\d+\.\d, \d+\.\d\]", paper._number(stats.interval([120.0, 140.0]), digits=1))


@pytest.mark.slow
def test_paper_figures_and_connectivity_rising_with_k(tmp_path: Path) -> None:
    proc = commnav("paper", "--out", str(tmp_path), "--runs", "4", "--steps", "150")
    assert proc.returncode == 0, proc.stderr[-2000:]
    for n in range(3, 10):
        width, height = png_size(tmp_path / f"fig{n}.png")
        assert width >= 500 and height >= 300
    readme = (tmp_path / "README.md").read_text()
    assert "--set channel.noise_floor_db=0, --seed 3" in readme
    assert all(f"| Fig. {n} " in readme for n in range(3, 10))
    for fig in ("fig6", "fig9"):
        rows = read_csv(tmp_path / f"{fig}.csv")
        by_k: dict[str, list[float]] = {}
        for r in rows:
            by_k.setdefault(r["channel.rician_k"], []).append(float(r["connected_fraction"]))
        mean = {k: sum(v) / len(v) for k, v in by_k.items()}
        assert set(mean) == {"0", "1", "2", "4", "8", "16"}
        low, high = (mean["0"] + mean["1"]) / 2, (mean["8"] + mean["16"]) / 2
        assert high > low, (fig, mean)  # connectivity rises with K (Figs. 6 and 9)


def test_a_sweep_through_the_process_stack_matches_the_in_process_sweep(tmp_path: Path) -> None:
    sweep = ["sweep", "--scenario", "fig8", "--vary", "channel.rician_k=0,16", "--runs", "1", "--steps", "40"]
    zenoh = commnav(*sweep, "--transport", "zenoh", "--jobs", "1", "--out", str(tmp_path / "z"))
    assert zenoh.returncode == 0, zenoh.stderr[-2000:]
    local = commnav(*sweep, "--out", str(tmp_path / "local"))
    assert local.returncode == 0, local.stderr[-2000:]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "transport"} for r in rows]  # noqa: E731
    assert strip(read_csv(tmp_path / "z" / "results.csv")) == strip(read_csv(tmp_path / "local" / "results.csv"))
    assert {r["transport"] for r in read_csv(tmp_path / "z" / "results.csv")} == {"zenoh"}
