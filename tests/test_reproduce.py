"""scripts/reproduce.py end to end on a tiny configuration (its --quick variant minus most steps)."""
import json
import subprocess
import sys
from pathlib import Path

from tests.script_module import load_script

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


def test_per_task_settings_reach_the_fit_and_an_explicit_steps_wins(tmp_path):
    from tests.train_data import write_tiny

    rep = load_script("reproduce")
    write_tiny(tmp_path / "sparse.h5", num_states=2, per_state=6, image_size=16)
    log = rep.Log(tmp_path, {})
    cfg = dict(rep.QUICK, steps=None, ae_steps=2,
               tuned={"tiny": {"*": ["--steps", "3"], "ndiv": ["--set", "samples_per_state=6", "--set", "hidden=24"],
                               "ndiv+codes": ["--set", "hidden=16"]}})
    for method in ("gan", "ndiv+codes"):
        rep.fit(log, tmp_path, "tiny", tmp_path / method, method, 0, cfg, 1)
    rep.fit(log, tmp_path, "other", tmp_path / "untuned", "ndiv", 0, dict(cfg, steps=2), 1)
    rep.fit(log, tmp_path, "tiny", tmp_path / "explicit", "ndiv", 0, dict(cfg, steps=2), 1)
    config = {p.name: json.loads((p / "config.json").read_text()) for p in tmp_path.iterdir() if p.is_dir()}
    assert config["gan"]["steps"] == 3 and config["gan"]["samples_per_state"] == 32  # "*" only
    codes = config["ndiv+codes"]
    assert (codes["steps"], codes["samples_per_state"], codes["latent_codes"]) == (3, 6, 8)  # the variant's too
    assert (codes["hidden"], config["explicit"]["hidden"]) == (16, 24)  # the row's own setting beats its method's
    assert (config["untuned"]["steps"], config["untuned"]["samples_per_state"]) == (2, 32)
    assert (config["explicit"]["steps"], config["explicit"]["samples_per_state"]) == (2, 6)  # --steps beats tuned
    assert rep.FULL["tuned"] == rep.TUNED and rep.QUICK["tuned"] == {}
