"""`fishocp simulate` end to end, and its bad-input behaviour (exit 2, key named, nothing written)."""
import csv
import json

import numpy as np
import pytest

from conftest import write_problem

GOOD = """
name: demo
horizon_s: 4
tail:
  stall_deg: 30
  law: {type: sinusoid, offset_deg: -9.5, amplitude_deg: 15.5, frequency_hz: 1.0}
output: {rate_hz: 50}
"""


def test_simulate_writes_trajectory_summary_and_plots(tmp_path, run_cli):
    f = write_problem(tmp_path, GOOD)
    out = tmp_path / "out"
    code, stdout, _ = run_cli("simulate", f, "--out", out)
    assert code == 0
    rows = list(csv.reader((out / "trajectory.csv").open()))
    assert rows[0] == "t,X,Y,psi,v_cx,v_cy,omega_z,theta,theta_ddot".split(",")
    t = np.array([float(r[0]) for r in rows[1:]])
    assert len(t) == 4 * 50 + 1 and t[0] == 0 and t[-1] == pytest.approx(4.0)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "done" and summary["fish"]["C_D"] == 2.44
    assert (out / "path.png").stat().st_size > 0 and (out / "states.png").exists()


def test_no_plots(tmp_path, run_cli):
    f = write_problem(tmp_path, GOOD)
    code, _, _ = run_cli("simulate", f, "--out", tmp_path / "o", "--no-plots")
    assert code == 0 and not (tmp_path / "o" / "path.png").exists()


def test_table_law(tmp_path, run_cli):
    tt = np.linspace(0, 4, 81)
    lines = ["t,theta_deg"] + [f"{a},{10 * np.sin(2 * np.pi * a)}" for a in tt]
    (tmp_path / "tail.csv").write_text("\n".join(lines) + "\n")
    f = write_problem(tmp_path, """
        horizon_s: 4
        tail: {law: {type: table, file: tail.csv}}
    """)
    code, _, err = run_cli("simulate", f, "--out", tmp_path / "o", "--no-plots")
    assert code == 0, err


BAD = [
    ("horizon_s: 4\nbogus: 1\n", "bogus"),
    ("horizon_s: 4\nfish: {C_DD: 2.0}\n", "fish.C_DD"),
    ("horizon_s: four\n", "horizon_s"),
    ("horizon_s: 0\n", "horizon_s"),
    ("horizon_s: -3\n", "horizon_s"),
    ("horizon_s: .nan\n", "horizon_s"),
    ("horizon_s: 4\nfish: {m_b: 0}\n", "fish.m_b"),
    ("horizon_s: 4\nfish: {m_b: -0.3}\n", "fish.m_b"),
    ("horizon_s: 4\nfish: {l1: 0}\n", "fish.l1"),
    ("horizon_s: 4\nfish: {l2: -1}\n", "fish.l2"),
    ("horizon_s: 4\nfish: {rho: 0}\n", "fish.rho"),
    ("horizon_s: 4\nfish: {C_D: .nan}\n", "fish.C_D"),
    ("horizon_s: 4\nfish: {J: abc}\n", "fish.J"),
    ("horizon_s: 4\ntail: {law: {type: table, file: missing.csv}}\n", "tail.law.file"),
    ("horizon_s: 4\ntail: {stall_deg: 0, law: {type: sinusoid, amplitude_deg: 1, frequency_hz: 1}}\n",
     "tail.stall_deg"),
    ("horizon_s: 4\ntail: {stall_deg: 90, law: {type: sinusoid, amplitude_deg: 1, frequency_hz: 1}}\n",
     "tail.stall_deg"),
    ("horizon_s: 4\ntail: {stall_deg: 120, law: {type: sinusoid, amplitude_deg: 1, frequency_hz: 1}}\n",
     "tail.stall_deg"),
    ("horizon_s: 4\ntail: {law: {type: sinusoid, amplitude_deg: 25, offset_deg: 10, frequency_hz: 1}}\n",
     "tail.law"),
    ("horizon_s: 4\ntail: {law: {type: sine, amplitude_deg: 1, frequency_hz: 1}}\n", "tail.law.type"),
    ("horizon_s: 4\ntail: {law: {type: sinusoid, amplitude_deg: free, frequency_hz: 1}}\n", "tail.law"),
    ("horizon_s: 4\ninitial_state: {X: 0, q: 1}\n", "initial_state.q"),
    ("horizon_s: 4\ninitial_state: moving\n", "initial_state"),
    ("horizon_s: [4\n", "YAML syntax error at line 2, column 1"),
]


@pytest.mark.parametrize("text,key", BAD)
def test_bad_input_exits_2_names_key_writes_nothing(tmp_path, run_cli, text, key):
    f = write_problem(tmp_path, text)
    out = tmp_path / "out"
    code, stdout, err = run_cli("simulate", f, "--out", out)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and str(f) in lines[0], err
    assert "Traceback" not in err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["p.yaml"]


def test_did_you_mean(tmp_path, run_cli):
    f = write_problem(tmp_path, "horizon_s: 4\ntail: {stal_deg: 20}\n")
    code, _, err = run_cli("simulate", f)
    assert code == 2 and "did you mean 'stall_deg'" in err


def test_failed_run_keeps_previous_results(tmp_path, run_cli):
    f = write_problem(tmp_path, GOOD)
    out = tmp_path / "out"
    assert run_cli("simulate", f, "--out", out, "--no-plots")[0] == 0
    before = (out / "trajectory.csv").read_bytes()
    write_problem(tmp_path, GOOD + "junk: 1\n")
    assert run_cli("simulate", f, "--out", out)[0] == 2
    assert (out / "trajectory.csv").read_bytes() == before


def test_help_explains_every_option(run_cli, capsys):
    with pytest.raises(SystemExit) as e:
        run_cli("simulate", "--help")
    assert e.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--out", "--no-plots", "problem"):
        assert opt in text


def test_help_lists_every_exit_code(run_cli, capsys):
    """`fishocp --help` names every exit code the CLI can return: its constants, the live
    loop's silent camera and the two signals' codes (fishocp.runtime.interrupt.EXIT_CODES)."""
    import re

    from fishocp.cli import main as cli
    from fishocp.runtime.interrupt import EXIT_CODES
    from fishocp.control.live import EXIT_CAMERA_SILENT

    with pytest.raises(SystemExit):
        run_cli("--help")
    text = " ".join(capsys.readouterr().out.split())
    codes = {v for k, v in vars(cli).items() if k.startswith("EXIT_") and isinstance(v, int)}
    codes |= set(EXIT_CODES.values()) | {EXIT_CAMERA_SILENT}
    listed = {int(c) for c in re.findall(r"\b(\d+) [a-z]", text.split("Exit codes:")[1])}
    assert codes <= listed, codes - listed
