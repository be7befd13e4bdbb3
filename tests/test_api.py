"""The Python API: simulate, swarm, sweep and load give the same runs as the CLI, as frozen Run records whose three
ways of being obtained agree on the digest and on every array."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import commnav_swarm
from commnav_swarm.errors import DataError, MissingExtra, UsageError
from commnav_swarm.recording.mcap_log import is_finished
from commnav_swarm.recording.report import FIGURES
from commnav_swarm.run import RunInterrupted
from commnav_swarm.scenario import ScenarioError
from commnav_swarm.summary import from_builtins, to_builtins
from tests.conftest import SUMMARY_KEYS
from tests.integration.swarm import alive, commnav

STEPS = 40


def assert_same_run(a: commnav_swarm.Run, b: commnav_swarm.Run) -> None:
    assert a.summary.history_sha256 == b.summary.history_sha256
    arrays_a, arrays_b = a.arrays(), b.arrays()
    assert arrays_a.keys() == arrays_b.keys()
    for name, array in arrays_a.items():
        np.testing.assert_array_equal(array, arrays_b[name], err_msg=name)  # NaN where both are NaN


@pytest.fixture(scope="module")
def simulated() -> commnav_swarm.Run:
    return commnav_swarm.simulate("fig3", steps=STEPS)


@pytest.fixture(scope="module")
def swarmed(tmp_path_factory: pytest.TempPathFactory) -> commnav_swarm.Run:
    return commnav_swarm.swarm("fig3", steps=STEPS, record=tmp_path_factory.mktemp("swarm") / "run.mcap")


def test_simulate_swarm_and_load_give_the_same_run(simulated, swarmed) -> None:
    loaded = commnav_swarm.load(swarmed.source)
    assert_same_run(simulated, swarmed)
    assert_same_run(simulated, loaded)
    assert simulated.summary == swarmed.summary == loaded.summary  # the same object as `commnav sim --json`
    assert swarmed.failures == () and swarmed.source.is_file()


def test_the_summary_is_what_the_cli_prints(simulated) -> None:
    cli = json.loads(commnav("sim", "--scenario", "fig3", "--steps", str(STEPS), "--json").stdout)
    assert to_builtins(simulated.summary) == cli and from_builtins(cli) == simulated.summary
    assert cli.keys() >= SUMMARY_KEYS


def test_a_run_is_frozen_and_documents_its_shapes(simulated) -> None:
    h, n = simulated.history, simulated.summary.robots
    assert h.positions_m.shape == (STEPS + 1, n, 2)
    assert h.target_m.shape == h.estimate_m.shape == (STEPS, 2)
    assert h.connected.shape == h.controlled.shape == h.shielded.shape == (STEPS, n)
    assert {"snr_db", "delivered", "src", "dst", "step", "kind"} <= h.links.keys()
    assert simulated.scenario.steps == STEPS and simulated.summary.scenario == simulated.scenario.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        simulated.summary = {}  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        h.positions_m[0, 0, 0] = 1.0
    assert "fig3" in repr(simulated) and "history_sha256" in repr(simulated)


def test_recording_a_simulated_run_gives_a_file_that_loads_as_the_run(simulated, tmp_path: Path) -> None:
    path = simulated.record(tmp_path / "again.mcap")
    assert_same_run(simulated, commnav_swarm.load(path))
    with pytest.raises(UsageError, match="already exists"):
        simulated.record(path)  # a recording is never replaced


def test_recording_a_swarm_run_copies_its_file(swarmed, tmp_path: Path) -> None:
    copy = swarmed.record(tmp_path / "copy.mcap")
    assert copy.read_bytes() == swarmed.source.read_bytes()


def test_overrides_take_python_values_as_set_does() -> None:
    as_dict = commnav_swarm.simulate("fig4", steps=20, overrides={"channel.rician_k": 2, "mode": "decentralized"})
    as_items = commnav_swarm.simulate("fig4", steps=20, overrides=["channel.rician_k=2", "mode=decentralized"])
    assert as_dict.summary == as_items.summary and as_dict.scenario.mode == "decentralized"
    other = commnav_swarm.simulate("fig4", steps=20, overrides={"channel.rician_k": 16, "mode": "decentralized"})
    assert other.summary.history_sha256 != as_dict.summary.history_sha256


def test_errors_are_the_clis_one_line_errors() -> None:
    with pytest.raises(ScenarioError, match=r"channel\.rician_k=hello"):
        commnav_swarm.simulate(overrides={"channel.rician_k": "hello"})
    with pytest.raises(ScenarioError, match="nosuch is not a scenario field"):
        commnav_swarm.simulate(overrides={"nosuch.k": 1})
    with pytest.raises(UsageError, match="--rate"):
        commnav_swarm.swarm(clock="realtime", rate_hz=0)
    with pytest.raises(UsageError, match="--vary nosuch"):
        commnav_swarm.sweep("fig3", vary={"nosuch.k": [1]}, runs=1)


BAD_CONTROLLER = Path(__file__).resolve().parent / "data" / "bad_controllers.py"


def test_every_documented_error_is_importable_from_the_package(tmp_path: Path, monkeypatch) -> None:
    """Each exception of ``commnav_swarm.ERRORS`` is named in the README and is exactly the class a real failure
    raises, so ``except commnav_swarm.X`` catches it; all but RunInterrupted (a KeyboardInterrupt) are
    CommnavErrors."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    raised: dict[str, type[BaseException]] = {}

    def catch(name: str, action) -> BaseException:
        with pytest.raises(BaseException) as caught:
            action()
        raised[name] = caught.type
        return caught.value

    catch("ScenarioError", lambda: commnav_swarm.simulate(overrides={"nosuch.k": 1}))
    run = commnav_swarm.simulate("fig3", steps=5)
    path = run.record(tmp_path / "run.mcap")
    catch("UsageError", lambda: run.record(path))
    bogus = tmp_path / "bogus.mcap"  # an MCAP's magic, then damage (a file that is no MCAP at all: UsageError)
    bogus.write_bytes(path.read_bytes()[:8] + b"\x00garbage" * 4)
    catch("DataError", lambda: commnav_swarm.load(bogus))
    broken = {"controller": f"{BAD_CONTROLLER}:raises"}
    catch("ControllerError", lambda: commnav_swarm.simulate("fig3", steps=5, overrides=broken))
    failed = catch("RunFailed", lambda: commnav_swarm.swarm("fig3", steps=5, overrides=broken, record=tmp_path / "f"))
    assert "my controller is broken" in str(failed)
    with monkeypatch.context() as patched:
        patched.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
        catch("MissingExtra", run.to_dataframe)
    for name, cls in raised.items():
        assert cls is getattr(commnav_swarm, name), name
    # RunInterrupted: test_ctrl_c_stops_the_swarm_cleanly; ExecutorLost: a Dask cluster that loses a task.
    assert set(commnav_swarm.ERRORS) == {*raised, "CommnavError", "RunInterrupted", "ExecutorLost"}
    for name in commnav_swarm.ERRORS:
        assert f"`{name}`" in readme, f"{name} is not documented in the README"
        assert name in commnav_swarm.__all__ and name in dir(commnav_swarm)
        cls = getattr(commnav_swarm, name)
        assert issubclass(cls, KeyboardInterrupt if name == "RunInterrupted" else commnav_swarm.CommnavError)


def test_load_refuses_what_is_not_a_recording(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"not an mcap file")
    with pytest.raises(UsageError, match="not an MCAP file"):  # a wrong argument, as for `log recover`
        commnav_swarm.load(bogus)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 10)
    with pytest.raises(DataError, match="not a readable commnav recording"):
        commnav_swarm.load(damaged)
    with pytest.raises(UsageError, match="no such file"):
        commnav_swarm.load(tmp_path / "missing.mcap")


def test_to_dataframe_has_one_row_per_step_and_robot(simulated) -> None:
    df = simulated.to_dataframe()
    n = simulated.summary.robots
    assert len(df) == STEPS * n and list(df["robot"][:n]) == list(range(n))
    per_robot = df.groupby("robot")["uplink_delivered"].mean()
    assert np.allclose(per_robot.to_numpy(), simulated.summary.connected_fraction)
    last = df[df["step"] == STEPS - 1]
    assert np.allclose(last[["x_m", "y_m"]].to_numpy(), simulated.summary.final.positions_m)
    assert np.allclose(last["sweet_spot_error_m"], simulated.summary.final.sweet_spot_error_m)
    assert df["uplink_snr_db"].notna().all()  # centralized: every robot sends a measurement every step


def test_report_writes_what_the_cli_writes(simulated, tmp_path: Path) -> None:
    written = simulated.report(tmp_path / "report")
    assert json.loads((tmp_path / "report" / "summary.json").read_text()) == json.loads(json.dumps(written))
    assert all((tmp_path / "report" / name).is_file() for name in FIGURES)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_sweep_returns_the_table_of_results_csv_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "k"
    table = commnav_swarm.sweep("fig3", vary={"channel.rician_k": [0, 16]}, runs=2, steps=20, out=out, jobs=1)
    assert len(table) == 2 * 2 * 4 and table["channel.rician_k"].tolist() == [0] * 8 + [16] * 8
    on_disk = read_csv(out / "results.csv")
    assert list(table.columns) == list(on_disk[0])
    assert [float(r["connected_fraction"]) for r in on_disk] == table["connected_fraction"].tolist()
    reused: list[tuple[int, int]] = []
    again = commnav_swarm.sweep(
        "fig3",
        vary={"channel.rician_k": [0, 16]},
        runs=2,
        steps=20,
        out=out,
        jobs=1,
        on_progress=lambda done, total, point: reused.append((done, total)) if point is None else None,
    )
    assert reused == [(4, 4)]  # every run was found saved: nothing computed again
    assert again.equals(table)
    per_run = commnav_swarm.sweep("fig3", vary={"channel.rician_k": [0, 16]}, runs=2, steps=20, out=out, per="run")
    runs_csv = read_csv(out / "runs.csv")
    assert list(per_run.columns) == list(runs_csv[0]) and len(per_run) == 2 * 2
    assert per_run["rmse_m"].tolist() == [float(r["rmse_m"]) for r in runs_csv]  # run-level figures, once per run
    cli = tmp_path / "cli"
    proc = commnav(
        "sweep", "--scenario", "fig3", "--vary", "channel.rician_k=0,16", "--runs", "2", "--steps", "20",
        "--out", str(cli),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert read_csv(cli / "results.csv") == on_disk  # the same sweep on the command line writes the same table


def test_sweep_without_pandas_returns_a_list_of_dicts(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    rows = commnav_swarm.sweep("fig3", vary={"mode": ["centralized", "decentralized"]}, runs=1, steps=10, jobs=1)
    assert isinstance(rows, list) and len(rows) == 2 * 4
    assert [r["mode"] for r in rows] == ["centralized"] * 4 + ["decentralized"] * 4
    with pytest.raises(MissingExtra, match=r"\[analysis\]"):
        commnav_swarm.simulate(steps=5).to_dataframe()


def test_sweep_and_report_leave_the_callers_matplotlib_alone(tmp_path: Path) -> None:
    """A notebook's backend and open figures survive sweep() and Run.report() (which draw their PNG files)."""
    code = f"""
import matplotlib
matplotlib.use("svg")
import matplotlib.pyplot as plt
plt.figure()
import commnav_swarm
commnav_swarm.sweep("fig3", vary={{"channel.rician_k": [0, 16]}}, runs=1, steps=5, jobs=1, out={str(tmp_path / "s")!r})
commnav_swarm.simulate("fig3", steps=5).report({str(tmp_path / "r")!r})
print(matplotlib.get_backend(), plt.get_fignums())
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[-2] == "svg [1]"
    assert (tmp_path / "s" / "sweep.png").stat().st_size > 0 and (tmp_path / "r" / "trajectories.png").is_file()


def node_children() -> list[int]:
    """Pids of this process's living `commnav node` children."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == os.getpid() and b"node" in argv:
            found.append(int(entry.name))
    return [pid for pid in found if alive(pid)]


def test_ctrl_c_stops_the_swarm_cleanly(tmp_path: Path) -> None:
    before = signal.getsignal(signal.SIGINT)
    record = tmp_path / "interrupted.mcap"

    def interrupt_at_step_5(figures: dict) -> None:
        if figures["step"] >= 5:
            signal.raise_signal(signal.SIGINT)  # what Ctrl-C in a terminal or a notebook delivers

    with pytest.raises(RunInterrupted) as caught:
        commnav_swarm.swarm("fig3", steps=2000, record=record, on_progress=interrupt_at_step_5)
    assert isinstance(caught.value, KeyboardInterrupt) and caught.type is commnav_swarm.RunInterrupted
    run = caught.value.run
    assert run is not None and 0 < run.summary.steps < 2000  # the steps the recording holds complete
    assert is_finished(record) and caught.value.record == record
    assert commnav_swarm.load(record).summary == run.summary
    assert node_children() == []  # every child was stopped
    assert signal.getsignal(signal.SIGINT) is before  # the caller's handler is back
