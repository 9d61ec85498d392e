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


def test_presets_reach_the_fit_and_an_explicit_steps_wins(tmp_path, monkeypatch):
    from ndiv_train.train import presets
    from tests.train_data import write_tiny

    rep = load_script("reproduce")
    shipped = tmp_path / "presets" / "tiny"
    shipped.mkdir(parents=True)
    (shipped / "gan.toml").write_text('method = "gan"\nsteps = 3\n')
    (shipped / "ndiv.toml").write_text('method = "ndiv"\nsteps = 3\nsamples_per_state = 6\nhidden = 24\n')
    (shipped / "ndiv+codes.toml").write_text('method = "ndiv"\nsteps = 3\nsamples_per_state = 6\nhidden = 16\n')
    monkeypatch.setattr(presets, "PRESETS_DIR", tmp_path / "presets")
    data = tmp_path / "data"
    write_tiny(data / "sparse.h5", num_states=2, per_state=6, image_size=16)
    log = rep.Log(tmp_path, {})
    cfg = dict(rep.QUICK, steps=None, ae_steps=2, presets=True)
    runs = tmp_path / "runs"
    for method in ("gan", "ndiv+codes"):
        rep.fit(log, data, "tiny", runs / method, method, 0, cfg, 1)
    rep.fit(log, data, "other", runs / "no-preset", "ndiv", 0, dict(cfg, steps=2), 1)
    rep.fit(log, data, "tiny", runs / "explicit", "ndiv", 0, dict(cfg, steps=2), 1)
    rep.fit(log, data, "tiny", runs / "quick", "ndiv", 0, dict(cfg, steps=2, presets=False), 1)
    config = {p.name: json.loads((p / "config.json").read_text()) for p in runs.iterdir()}
    assert config["gan"]["steps"] == 3 and config["gan"]["samples_per_state"] == 32  # the gan row's file
    codes = config["ndiv+codes"]
    assert (codes["steps"], codes["samples_per_state"], codes["latent_codes"], codes["hidden"]) == (3, 6, 8, 16)
    assert (config["no-preset"]["steps"], config["no-preset"]["samples_per_state"]) == (2, 32)
    assert (config["explicit"]["steps"], config["explicit"]["samples_per_state"]) == (2, 6)  # --steps beats the file
    assert (config["quick"]["samples_per_state"], config["quick"]["hidden"]) == (32, 128)  # presets off
    assert rep.FULL["presets"] and not rep.QUICK["presets"]
