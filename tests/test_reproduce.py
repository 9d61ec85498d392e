"""scripts/reproduce.py end to end on a tiny configuration (its --quick variant minus most steps)."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_reproduce_runs_every_stage_and_resumes(tmp_path):
    argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--quick", "--out", str(tmp_path),
            "--methods", "gan,ndiv", "--seeds", "0", "--steps", "15", "--ae-steps", "5", "--dense-n", "600",
            "--n-eval", "300", "--jobs", "1"]
    done = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    log = json.loads((tmp_path / "reproduce.json").read_text())
    labels = [s["label"] for s in log["steps"]]
    assert labels[0] == "generate ball" and "fit ball-ndiv-s0" in labels and labels[-1] == "report"
    assert "resimulate ball-gan-s0" in labels and log["total_seconds"] > 0
    table = json.loads((tmp_path / "report" / "table1.json").read_text())["table"]["ball"]
    assert {"gan", "gan+drs", "ndiv", "ndiv+drs", "oracle", "uniform"} <= set(table)
    assert table["ndiv"]["outcome_validity"]["count"] == 1
    assert (tmp_path / "report" / "fig2_ball.png").exists() and (tmp_path / "report" / "fig3_ball.png").exists()
    # a second call finds everything done: no generate, fit work or evaluation is repeated
    again = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    labels = [s["label"] for s in json.loads((tmp_path / "reproduce.json").read_text())["steps"]]
    assert not any(l.startswith(("generate", "evaluate")) for l in labels)
