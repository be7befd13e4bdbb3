"""One CLI dialect: one default scenario, one name per option (old names kept, with a warning), choices in the
help, --out that never overwrites without --force, the same run options on sim, up and sweep, and a README whose
stated defaults are the commands' own."""

from __future__ import annotations

import csv
import json
import os
import pty
import re
import subprocess
from pathlib import Path
from typing import Any

import pytest
import typer
from commnav_cli.app import app

from commnav_swarm.recording.mcap_log import read_metadata
from tests.integration.swarm import commnav
from tests.test_usage_errors import one_line_error

ROOT = Path(__file__).resolve().parents[1]


def commands() -> dict[str, Any]:
    """Every command of the app by its path (``sim``, ``log info`` …), as the option parser sees it."""
    found: dict[str, Any] = {}

    def walk(command: Any, path: str) -> None:
        subcommands = getattr(command, "commands", None)
        if subcommands is None:
            found[path] = command
            return
        for name, sub in subcommands.items():
            walk(sub, f"{path} {name}".strip())

    walk(typer.main.get_command(app), "")
    return found


def defaults_of(flag: str) -> dict[str, Any]:
    """Command path → the default of its option ``flag``, for every command that has it."""
    out = {}
    for path, command in commands().items():
        for param in command.params:
            if flag in getattr(param, "opts", ()):
                out[path] = param.default
    return out


def test_sim_up_sweep_and_channel_sample_default_to_one_scenario() -> None:
    scenarios = defaults_of("--scenario")
    assert {"sim", "up", "sweep", "channel sample"} <= set(scenarios)
    assert len({scenarios[c] for c in ("sim", "up", "sweep", "channel sample")}) == 1, scenarios


def test_one_name_per_option_across_commands() -> None:
    """The router and secure-config spell the Zenoh configuration and the certificates as up and node do."""
    visible = {
        path: {opt for p in c.params if not getattr(p, "hidden", False) for opt in getattr(p, "opts", ())}
        for path, c in commands().items()
    }
    assert "--zenoh-config" in visible["router"] and "--config" not in visible["router"]
    assert "--zenoh-config" in visible["up"] and "--zenoh-config" in visible["node"]
    assert "--certs" in visible["secure-config"] and "--certs-dir" not in visible["secure-config"]
    assert "--certs" in visible["up"]


def test_an_old_option_name_still_works_with_a_warning(tmp_path: Path) -> None:
    old = commnav("secure-config", "--out", str(tmp_path / "z"), "--robots", "1", "--certs-dir", "/certs/here")
    assert old.returncode == 0, old.stderr
    assert old.stderr.strip() == "commnav: warning: --certs-dir is deprecated, use --certs"
    assert "/certs/here/ca.crt" in (tmp_path / "z" / "router.json5").read_text()
    both = commnav("secure-config", "--out", str(tmp_path / "y"), "--certs", "/a", "--certs-dir", "/b")
    one_line_error(both, mentions=("--certs-dir", "--certs"))
    assert not (tmp_path / "y").exists()
    router = commnav("router", "--config", str(tmp_path / "missing.json5"))
    lines = router.stderr.strip().splitlines()
    assert router.returncode == 2 and lines[0] == "commnav: warning: --config is deprecated, use --zenoh-config"
    assert lines[1:] == [f"commnav: error: --zenoh-config {tmp_path / 'missing.json5'}: no such file"]


@pytest.mark.parametrize(
    ("command", "flag", "choices"),
    [
        ("up", "--mode", "<centralized|decentralized>"),
        ("up", "--clock", "<lockstep|realtime>"),
        ("sim", "--mode", "<centralized|decentralized>"),
        ("sweep", "--mode", "<centralized|decentralized>"),
        ("sweep", "--transport", "<inprocess|zenoh>"),
        ("sweep", "--executor", "<local|dask>"),
        ("paper", "--executor", "<local|dask>"),
    ],
)
def test_help_shows_the_allowed_choices(command: str, flag: str, choices: str) -> None:
    shown = commnav(command, "--help").stdout
    assert re.search(rf"{flag} {re.escape(choices)}", shown), shown
    line = one_line_error(commnav(command, flag, "nonsense"), mentions=(flag, "nonsense"))  # before any work
    assert all(choice in line for choice in choices.strip("<>").split("|"))


def test_help_names_what_scenario_set_and_vary_take() -> None:
    shown = commnav("sweep", "--help").stdout
    assert "--scenario PRESET|FILE.toml" in shown and "--set PATH=VALUE" in shown and "--vary PATH=V1,V2" in shown


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_out_never_overwrites_without_force(recording: Path, tmp_path: Path) -> None:
    """report, secure-config and channel sample refuse to replace an earlier run's files (one line, nothing
    changed) unless given --force."""
    report = tmp_path / "report"
    assert commnav("report", str(recording), "--out", str(report)).returncode == 0
    (report / "notes.txt").write_text("mine")
    before = snapshot(report)
    one_line_error(commnav("report", str(recording), "--out", str(report)), mentions=("--out", "--force"))
    assert snapshot(report) == before
    assert commnav("report", str(recording), "--out", str(report), "--force").returncode == 0
    assert (report / "notes.txt").read_text() == "mine"  # --force replaces the report's own files only

    config = tmp_path / "zenoh"
    assert commnav("secure-config", "--out", str(config), "--robots", "1").returncode == 0
    before = snapshot(config)
    one_line_error(commnav("secure-config", "--out", str(config), "--robots", "1"), mentions=("router.json5",))
    assert snapshot(config) == before
    assert commnav("secure-config", "--out", str(config), "--robots", "1", "--force").returncode == 0

    line = tmp_path / "line.csv"
    sample = ("channel", "sample", "--from", "-10,2", "--to", "-9,2", "--points", "3", "--out", str(line))
    assert commnav(*sample).returncode == 0
    line.write_text("kept")
    one_line_error(commnav(*sample), mentions=("--out", "--force"))
    assert line.read_text() == "kept"
    assert commnav(*sample, "--force").returncode == 0 and line.read_text() != "kept"


def test_sweep_takes_robots_and_mode(tmp_path: Path) -> None:
    proc = commnav("sweep", "--runs", "1", "--steps", "5", "--robots", "2", "--mode", "decentralized", "--jobs", "1",
                   "--out", str(tmp_path / "s"), "--json")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    json.loads(proc.stdout)
    rows = list(csv.DictReader((tmp_path / "s" / "results.csv").open()))
    assert len(rows) == 2 and {r["mode"] for r in rows} == {"decentralized"}
    plain = commnav("sweep", "--runs", "1", "--steps", "5", "--jobs", "1", "--out", str(tmp_path / "p"))
    assert plain.returncode == 0 and len(list(csv.DictReader((tmp_path / "p" / "results.csv").open()))) == 4


def test_paper_checks_its_seed_and_set_before_any_work(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    one_line_error(commnav("paper", "--set", "nosuch.k=1", "--runs", "2", "--out", str(out)), mentions=("nosuch",))
    one_line_error(
        commnav("paper", "--set", "channel.rician_k=3", "--runs", "2", "--out", str(out)),
        mentions=("--set channel.rician_k=3", "channel.rician_k"),
    )
    one_line_error(commnav("paper", "--seed", "x", "--out", str(out)), mentions=("--seed",))
    assert not out.exists()


def test_a_scenario_name_is_in_the_recording_and_its_default_name(tmp_path: Path) -> None:
    scenario = tmp_path / "named.toml"
    scenario.write_text('extends = "fig3"\nname = "my trial/1"\n')
    record = tmp_path / "r.mcap"
    proc = commnav("sim", "--scenario", str(scenario), "--steps", "3", "--record", str(record), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["scenario"] == "my trial/1"
    assert read_metadata(record)["scenario_name"] == "my trial/1"


def test_progress_is_off_when_piped_and_transient_on_a_terminal(recording: Path, tmp_path: Path) -> None:
    """Piped: nothing but the result (no bar). On a terminal: a spinner while the work takes over a second, gone
    before the error, which stays the last line."""
    piped = commnav("report", str(recording), "--out", str(tmp_path / "a"))
    assert piped.returncode == 0 and piped.stderr == ""
    late = tmp_path / "late.py"
    late.write_text(LATE_FAILURE)
    ok, _ = on_a_terminal("sim", "--steps", "5000")  # a few seconds: past the spinner's one-second delay
    assert ok == 0 and "simulating fig3" in _, _  # the spinner was drawn
    # fails two seconds into the run (not at a step: a faster step must not end the run before the spinner shows)
    code, text = on_a_terminal("sim", "--steps", "1000000", "--set", f"controller={late}:fails_late")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert code == 5 and "simulating fig3" in text, lines
    assert lines[-1].startswith("commnav: error: controller") and "fails_late" in lines[-1], lines


LATE_FAILURE = """\
import time

import numpy as np


START = []


def fails_late(obs):
    if not START:  # the first call: the run has started
        START.append(time.monotonic())
    if time.monotonic() - START[0] > 2.0:
        raise RuntimeError("late")
    return np.zeros((len(obs.controlled), 2))
"""


def on_a_terminal(*args: str) -> tuple[int, str]:
    """Run ``commnav`` with stderr on a pseudo-terminal; its exit code and what the terminal shows (escape codes
    removed, carriage returns as line breaks)."""
    leader, follower = pty.openpty()
    proc = subprocess.Popen(["commnav", *args], stdout=subprocess.DEVNULL, stderr=follower, stdin=subprocess.DEVNULL,
                            env={**os.environ, "COLUMNS": "200", "TERM": "xterm"})  # fmt: skip
    os.close(follower)
    seen = b""
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # the last writer closed it
            break
        if not chunk:
            break
        seen += chunk
    os.close(leader)
    code = proc.wait(timeout=120)
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", seen.decode(errors="replace")).replace("\r", "\n")
    return code, text


# How the README states an option's default: "`--clock lockstep` (default)", "`--runs` seeds (default 20)",
# "(up to `--join-timeout`, default 60 s …)", "`--max-age` (default: 5 s)".
README_DEFAULTS = (
    re.compile(r"`(--[a-z][a-z-]*) ([^`\s]+)` \(default\)"),
    re.compile(r"`(--[a-z][a-z-]*)`[^`()]{0,16}[,(] ?default:? `?([0-9][0-9.]*|[a-z][a-z0-9_-]*)`?(?=[\s,;)`])"),
    re.compile(r"`(--[a-z][a-z-]*)`, ([0-9][0-9.]*) s\b"),  # "(up to `--join-timeout`, 60 s)"
)


def readme_defaults() -> list[tuple[str, str]]:
    text = (ROOT / "README.md").read_text()
    return [(m.group(1), m.group(2)) for pattern in README_DEFAULTS for m in pattern.finditer(text)]


def same_value(stated: str, default: Any) -> bool:
    try:
        return float(stated) == float(default)
    except (TypeError, ValueError):
        return stated == str(default)


def test_the_readme_states_the_commands_own_defaults() -> None:
    statements = readme_defaults()
    assert ("--join-timeout", "60") in statements and ("--clock", "lockstep") in statements  # the patterns work
    for flag, stated in statements:
        defaults = {path: d for path, d in defaults_of(flag).items() if d is not None}
        assert defaults, f"README states a default for {flag}, which no command has"
        assert any(same_value(stated, d) for d in defaults.values()), (flag, stated, defaults)
