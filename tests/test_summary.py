"""The typed run summary (commnav_swarm.summary): ``commnav sim --json`` prints what it printed when the summary was a
dict, the README's fields are its fields, a decoded object reads back as the same summary, and a sweep recomputes a
saved run whose summary lacks a field instead of failing on it."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import msgspec
import pytest

import commnav_swarm
import commnav_swarm.summary as summary_module
from commnav_swarm.analysis.sweep import SweepSpec, run_sweep
from commnav_swarm.summary import Final, Summary, from_builtins, to_builtins, to_json
from tests.conftest import SUMMARY_KEYS
from tests.integration.swarm import commnav

DATA = Path(__file__).parent / "data"
README = Path(__file__).parents[1] / "README.md"


def test_sim_json_prints_the_bytes_printed_before_the_summary_was_typed() -> None:
    """tests/data/fig3_summary_60.json is the stdout of the same command on the commit before the typed summary,
    with the ``operating_point``, ``uplinks`` and ``late_envelopes`` added since (checked then: the file less those
    keys was the old bytes)."""
    proc = commnav("sim", "--scenario", "fig3", "--steps", "60", "--json")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == (DATA / "fig3_summary_60.json").read_text()


def test_a_decentralized_learned_summary_encodes_as_before() -> None:
    """fig8 (decentralized, nulls among the figures): the same text as the dict of the commit before."""
    run = commnav_swarm.simulate("fig8", steps=40)
    assert to_json(run.summary) + "\n" == (DATA / "fig8_summary_40.json").read_text()


def test_the_readme_documents_exactly_the_summary_fields() -> None:
    """The README's `--json` paragraph names every top-level field and the ``final`` ones, and no other."""
    text = README.read_text()
    start = text.index("`--json` prints exactly one JSON object")
    paragraph = text[start : text.index("The same scenario and seed", start)]
    named = set(re.findall(r"\b([a-z][a-z0-9_]*)\b", paragraph.replace("final.{", "final, {")))
    fields = set(Summary.__struct_fields__)
    assert fields >= SUMMARY_KEYS
    assert fields - named == set(), "fields the README does not document"
    final = re.search(r"final\.\{([^}]*)\}", paragraph)
    assert final is not None
    assert {f.strip() for f in final.group(1).split(",")} == set(Final.__struct_fields__)


def test_a_decoded_summary_reads_back_as_the_same_record() -> None:
    run = commnav_swarm.simulate("fig3", steps=20)
    decoded = json.loads(to_json(run.summary))
    assert from_builtins(decoded) == run.summary and to_builtins(run.summary) == decoded
    del decoded["rejected"]
    with pytest.raises(msgspec.ValidationError, match="rejected"):
        from_builtins(decoded)


def test_a_sweep_recomputes_a_saved_run_whose_summary_lacks_a_field(tmp_path: Path) -> None:
    """A run saved by an earlier version (here: without ``missed_uplinks``) is computed again, not read as broken."""
    spec = SweepSpec("fig3", (), runs=2, steps=8)
    first = run_sweep(spec, tmp_path, jobs=1)
    assert (first.computed, first.reused) == (2, 0)
    saved = sorted((tmp_path / "runs").glob("*.json"))
    old = json.loads(saved[0].read_text())
    del old["summary"]["missed_uplinks"]
    saved[0].write_text(json.dumps(old))
    again = run_sweep(spec, tmp_path, jobs=1)
    assert (again.computed, again.reused) == (1, 1)
    assert "missed_uplinks" in json.loads(saved[0].read_text())["summary"]  # saved again, whole
    assert again.rows == first.rows


def test_every_summary_field_has_a_docstring() -> None:
    """The fields are the documentation of the JSON object (the API reference renders them)."""
    tree = ast.parse(Path(summary_module.__file__).read_text())
    undocumented = []
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        body = cls.body
        for i, stmt in enumerate(body):
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                doc = body[i + 1] if i + 1 < len(body) else None
                if not (isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant)):
                    undocumented.append(f"{cls.name}.{stmt.target.id}")
    assert undocumented == []
