"""Controllers are plugins: the built-ins and a user's file run in sim, up and sweeps; misbehaviour is one error."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from commnav_swarm import sim
from commnav_swarm.control import Observation, builtins, harness
from commnav_swarm.control.registry import ControllerError, load_controller
from commnav_swarm.errors import UsageError
from commnav_swarm.history import summary
from commnav_swarm.summary import to_json
from tests.conftest import prepared
from tests.integration.swarm import commnav, summary_of

ROOT = Path(__file__).resolve().parents[1]
BAD = ROOT / "tests" / "data" / "bad_controllers.py"
EXAMPLE = ROOT / "examples" / "ring_keeper.toml"


@pytest.mark.parametrize("name", sorted(builtins()))
@pytest.mark.parametrize("mode", ["centralized", "decentralized"])
def test_every_builtin_runs_and_keeps_the_robots_apart(name: str, mode: str) -> None:
    s = summary(sim.run(*prepared("fig4", f"controller={name}", f"mode={mode}", "steps=80")))
    assert s.min_clearance_m > 0.0 and s.steps == 80
    assert all(e is not None and np.isfinite(e) for e in s.final.sweet_spot_error_m)


def test_paper_nf_is_the_default_and_moves_towards_the_ring() -> None:
    assert prepared("fig3")[0].controller == "paper-nf"
    s = summary(sim.run(*prepared("fig3", "steps=120")))
    assert s.convergence_step is not None


def observation(controlled: tuple[int, ...]) -> Observation:
    scn, env = prepared("fig3")
    positions = {j: r.position_m for j, r in enumerate(scn.robots)}
    return harness.observe(env.control.frame, 0, controlled, positions, env.prior, controlled)


def test_the_observation_is_read_only_and_carries_units() -> None:
    obs = observation((0, 1))
    assert obs.positions_m.shape == (4, 2) and not obs.positions_m.flags.writeable
    assert obs.believed_snr_db(np.array([[0.0, 0.0]])).shape == (1,)
    assert obs.params["kappa"] == 30.0  # the [navigation] table, overlaid by [controller_params]


@pytest.mark.parametrize(("attr", "message"), [("raises", "raised RuntimeError"), ("nan", "not finite"),
                                               ("wrong_shape", "shape")])  # fmt: skip
def test_a_misbehaving_controller_is_one_error_naming_it(attr: str, message: str) -> None:
    scn, env = prepared("fig3", f"controller={BAD}:{attr}")
    with pytest.raises(ControllerError, match=message) as caught:
        control = env.control
        obs = harness.observe(control.frame, 0, (0,), {0: scn.robots[0].position_m}, env.prior, (0,))
        harness.plan(control.controller, obs, control.shield, control.name)
    assert attr in str(caught.value)


def test_unknown_controllers_are_usage_errors() -> None:
    for spec in ("nosuch", "nosuch.module:x", f"{BAD}:missing", "/no/such/file.py:x"):
        with pytest.raises(UsageError):
            load_controller(spec)


def test_a_broken_controller_stops_sim_with_one_line() -> None:
    proc = commnav("sim", "--set", f"controller={BAD}:raises", "--steps", "5")
    assert proc.returncode == 5 and "Traceback" not in proc.stderr
    line = BAD.read_text().splitlines().index('    raise RuntimeError("my controller is broken")') + 1
    assert proc.stderr.strip().splitlines() == [
        f"commnav: error: controller '{BAD}:raises' raised RuntimeError: my controller is broken "
        f"(at {BAD}:{line} in raises)"
    ]


def test_the_example_runs_in_sim_as_a_swarm_and_in_a_sweep(tmp_path: Path) -> None:
    """The worked example: same digest in process and as lockstep processes; a sweep against the built-ins."""
    sim_ = summary_of(commnav("sim", "--scenario", str(EXAMPLE), "--steps", "40", "--json"))
    up = commnav("up", "--scenario", str(EXAMPLE), "--steps", "40", "--record", str(tmp_path / "r.mcap"), "--json")
    assert up.returncode == 0, up.stderr[-2000:]
    assert summary_of(up)["history_sha256"] == sim_["history_sha256"]
    values = f"paper-nf,{ROOT / 'examples/controllers/ring_keeper.py'}:RingKeeper"
    sweep = commnav("sweep", "--scenario", "fig4", "--vary", f"controller={values}", "--runs", "2", "--steps", "40",
                    "--out", str(tmp_path / "s"))  # fmt: skip
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    rows = (tmp_path / "s" / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 4  # header, controllers × runs × robots


@pytest.mark.parametrize(("name", "mode"), [("nf-no-comm", "decentralized"), ("cbf-connectivity", "centralized")])
def test_builtins_in_lockstep_processes_equal_the_simulator(tmp_path: Path, name: str, mode: str) -> None:
    """The node that calls the controller loads it (robots when decentralized, the base when centralized)."""
    args = ("--scenario", "fig4", "--set", f"controller={name}", "--mode", mode, "--steps", "40")
    up = commnav("up", *args, "--record", str(tmp_path / "r.mcap"), "--json")
    assert up.returncode == 0, up.stderr[-2000:]
    assert summary_of(up)["history_sha256"] == summary_of(commnav("sim", *args, "--json"))["history_sha256"]


def test_a_broken_robot_controller_fails_the_swarm_cleanly(tmp_path: Path) -> None:
    """Decentralized: the robots call the controller; the first failure ends the run, with its message, no hang."""
    up = commnav("up", "--set", f"controller={BAD}:raises", "--mode", "decentralized", "--steps", "30",
                 "--record", str(tmp_path / "r.mcap"), "--phase-timeout", "3", timeout_s=120)  # fmt: skip
    assert up.returncode == 1, up.stderr[-2000:]
    assert "my controller is broken" in up.stderr and "Traceback" not in up.stderr


def test_a_controller_that_stands_still_is_deterministic() -> None:
    a = summary(sim.run(*prepared("fig3", f"controller={BAD}:Still", "steps=20")))
    b = json.loads(to_json(summary(sim.run(*prepared("fig3", f"controller={BAD}:Still", "steps=20")))))
    assert a.history_sha256 == b["history_sha256"]
    assert a.final.positions_m == [list(r.position_m) for r in prepared("fig3")[0].robots]


THIRD_STEP_FAILS = """\
import numpy as np


class ThirdStepFails:
    def controls(self, obs):
        if obs.step == 2 and 0 in obs.controlled:
            return self.broken(obs)
        return np.zeros((len(obs.controlled), 2))

    def broken(self, obs):
        return np.zeros(2) + {}["no such key"]
"""


def third_step_controller(tmp_path: Path) -> tuple[str, str]:
    """A user's controller file that raises in its 3rd step (step 2) where it controls robot 0, and the
    ``file:line`` of the raising line."""
    path = tmp_path / "my_controller.py"
    path.write_text(THIRD_STEP_FAILS)
    line = THIRD_STEP_FAILS.splitlines().index('        return np.zeros(2) + {}["no such key"]') + 1
    return f"{path}:ThirdStepFails", f"{path}:{line}"


def test_a_user_controller_error_names_its_file_and_line(tmp_path: Path) -> None:
    """sim: the one line names the user's file and line; --debug prints the controller's traceback before it."""
    spec, where = third_step_controller(tmp_path)
    proc = commnav("sim", "--set", f"controller={spec}", "--steps", "6")
    assert proc.returncode == 5
    assert proc.stderr.strip().splitlines() == [
        f"commnav: error: controller {spec!r} raised KeyError: 'no such key' (at {where} in broken)"
    ]
    debug = commnav("--debug", "sim", "--set", f"controller={spec}", "--steps", "6")
    lines = debug.stderr.strip().splitlines()
    assert debug.returncode == 5 and lines[-1] == proc.stderr.strip()
    path, line = where.rsplit(":", 1)
    trace = "\n".join(lines[:-1])
    assert trace.startswith("Traceback") and f'File "{path}", line {line}, in broken' in trace
    assert f'File "{path}", line 7, in controls' in trace  # the caller inside the user's code too
    assert "harness.py" not in trace  # the controller's frames, not the library's


def test_a_failing_robot_controller_under_up_is_its_own_line(tmp_path: Path) -> None:
    """up: the failing robot's error is one stderr line naming the file and line (its log keeps the traceback),
    and a line saying the run stopped early comes before the summary."""
    spec, where = third_step_controller(tmp_path)
    up = commnav("up", "--set", f"controller={spec}", "--mode", "decentralized", "--robots", "2", "--steps", "40",
                 "--record", str(tmp_path / "r.mcap"), "--phase-timeout", "3", timeout_s=120)  # fmt: skip
    assert up.returncode == 1, up.stderr[-2000:]
    lines = up.stderr.splitlines()
    errors = [ln for ln in lines if f"raised KeyError: 'no such key' (at {where} in broken)" in ln]
    assert len(errors) == 1 and errors[0].startswith("commnav: robot 0 exited with code 5: controller"), lines
    assert " | " not in errors[0]
    log = Path(errors[0].rsplit("(traceback in ", 1)[1].rstrip(")"))
    assert f'File "{where.rsplit(":", 1)[0]}", line {where.rsplit(":", 1)[1]}, in broken' in log.read_text()
    early = [i for i, ln in enumerate(lines) if re.match(r"commnav: the run stopped early: \d+ of 40 steps", ln)]
    assert early and early[0] > lines.index(errors[0]), lines
    assert re.search(r"\d+ of 40 steps completed", up.stdout)  # the summary follows, on stdout
