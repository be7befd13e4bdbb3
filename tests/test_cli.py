"""The command line: --version, --help, and the JSON summary contract of ``commnav sim --json``."""

from __future__ import annotations

import json
import subprocess
import sys

from commnav_swarm import __version__
from tests.conftest import SUMMARY_KEYS

FINAL = {"sweet_spot_error_m", "positions_m", "target_m", "estimate_m"}


def commnav(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["commnav", *args], capture_output=True, text=True, timeout=300)


def test_version_and_help() -> None:
    assert commnav("--version").stdout.strip() == f"commnav {__version__}"
    helped = commnav("--help")
    assert helped.returncode == 0 and "sim" in helped.stdout
    assert commnav("sim", "--help").returncode == 0


def test_sim_json_prints_exactly_one_object_with_the_contract_keys() -> None:
    proc = commnav("sim", "--scenario", "fig8", "--steps", "30", "--seed", "4", "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)  # the whole stdout is one JSON document
    assert summary.keys() >= SUMMARY_KEYS and summary["final"].keys() >= FINAL
    assert (summary["scenario"], summary["mode"], summary["seed"], summary["steps"]) == (
        "fig8",
        "decentralized",
        4,
        30,
    )
    n = summary["robots"]
    assert len(summary["connected_fraction"]) == n and len(summary["final"]["sweet_spot_error_m"]) == n
    assert len(summary["final"]["positions_m"]) == n and len(summary["history_sha256"]) == 64


def test_mode_option_and_readable_output() -> None:
    proc = commnav("sim", "--steps", "10", "--mode", "decentralized")
    assert proc.returncode == 0 and "decentralized" in proc.stdout and "history sha256" in proc.stdout


def test_module_entry_point_matches_console_script() -> None:
    a = subprocess.run(
        [sys.executable, "-m", "commnav_cli.app", "sim", "--steps", "5", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    b = commnav("sim", "--steps", "5", "--json")
    assert json.loads(a.stdout)["history_sha256"] == json.loads(b.stdout)["history_sha256"]
