"""``opspace faults``: the campaign's table and files (the interruption fault: the cheapest; the
others' figures are the properties tested in test_cooperation, test_bus, test_person_contact)."""

from __future__ import annotations

import json

import numpy as np

from opspace import cli
from opspace.faults import run_campaign, table


def test_interruption_fault_row_and_files(tmp_path):
    rows = run_campaign(tmp_path, only=("interrupt",), progress=False)
    assert [r["fault"] for r in rows] == ["Ctrl-C at step 500 of a 2000-step run (reach)"]
    r = rows[0]
    folder = tmp_path / "interrupted_reach"
    n = len(np.load(folder / "log.npz")["time"])
    assert n == 499 and r["survived"] and r["metrics"]["steps_written"] == n
    assert json.loads((folder / "metrics.json").read_text())["status"] == "interrupted"
    md = (tmp_path / "faults.md").read_text().splitlines()
    assert md[0] == "| fault | figure | verdict |" and md[2].endswith("| survived |")
    saved = json.loads((tmp_path / "faults.json").read_text())["rows"]
    assert saved[0]["fault"] == r["fault"] and saved[0]["survived"] is True
    assert table([{**r, "survived": False}]).endswith("| NOT SURVIVED |")


def test_cli_faults_bad_group(capsys):
    assert cli.main(["faults", "--only", "nope"]) == 2
    assert "invalid choice" in capsys.readouterr().err
