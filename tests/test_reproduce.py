"""scripts/reproduce.py end to end on a tiny configuration (its --quick variant minus most steps)."""
import json
import subprocess
import sys
from pathlib import Path

from tests.script_module import SCRIPTS, load_script

ROOT = Path(__file__).resolve().parents[1]


def test_reproduce_runs_every_stage_and_resumes(tmp_path):
    argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--quick", "--out", str(tmp_path),
            "--methods", "gan,ndiv", "--seeds", "0", "--steps", "15", "--ae-steps", "5", "--dense-n", "600",
            "--n-eval", "300", "--jobs", "1", "--planning", "--planning-goals", "10"]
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
    assert "planning ball" in labels and "# Planning" in (tmp_path / "report" / "table1.md").read_text()
    planning = json.loads((tmp_path / "report" / "table1.json").read_text())["planning"]["ball"]
    assert set(planning["rows"]) == {"gan", "ndiv", "gan+search", "ndiv+search", "random", "replay", "oracle"}
    assert json.loads((tmp_path / "planning" / "planning-ball.json").read_text())["goals_per_state"] == 10
    # a second call finds everything done: no generate, fit work or evaluation is repeated
    again = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    labels = [s["label"] for s in json.loads((tmp_path / "reproduce.json").read_text())["steps"]]
    assert not any(l.startswith(("generate", "evaluate", "planning")) for l in labels)


def test_presets_reach_the_fit_and_an_explicit_steps_wins(tmp_path):
    from tests.train_data import write_tiny

    rep = load_script("reproduce")
    data = tmp_path / "data"
    write_tiny(data / "sparse.h5", num_states=2, per_state=6, image_size=16, task="ball")  # the ball presets apply
    log = rep.Log(tmp_path, {})
    cfg = dict(rep.QUICK, steps=2, ae_steps=2, presets=True)
    runs = tmp_path / "runs"
    for row in ("vae", "ndiv", "ndiv+codes"):
        rep.fit(log, data, "ball", runs / row, row, 0, cfg, 1)
    rep.fit(log, data, "ball", runs / "msgan", "msgan", 0, cfg, 1)  # no preset ships for it
    rep.fit(log, data, "ball", runs / "quick", "ndiv", 0, dict(cfg, presets=False), 1)
    rep.fit(log, data, "ball", runs / "ndiv", "ndiv", 0, cfg, 1)  # finished: resumed, keeping its preset
    config = {p.name: json.loads((p / "config.json").read_text()) for p in runs.iterdir()}
    picked = {name: (c["preset"], c["samples_per_state"], c["steps"]) for name, c in config.items()}
    assert picked == {"vae": ("ball/vae", 32, 2), "ndiv": ("ball/ndiv", 512, 2), "ndiv+codes": ("ball/ndiv+codes", 512, 2),
                      "msgan": ("none", 32, 2), "quick": ("none", 32, 2)}  # --steps beats every preset's
    assert (config["ndiv+codes"]["latent_codes"], config["ndiv+codes"]["ndiv_lambda"]) == (8, 40.0)
    rows = {"vae": ("vae", cfg), "ndiv": ("ndiv", cfg), "ndiv+codes": ("ndiv+codes", cfg), "msgan": ("msgan", cfg),
            "quick": ("ndiv", dict(cfg, presets=False))}
    for name, (row, c) in rows.items():  # what f_donors compares is what each fit wrote, field for field
        assert rep.row_config("ball", row, c).to_dict() == config[name], name
    assert rep.FULL["presets"] and rep.QUICK["presets"]  # the quick run starts from the presets too
    assert rep.QUICK["quick_configs"] and not rep.FULL["quick_configs"]


def test_multi_state_tasks_get_ten_held_out_states_and_image_only_states(tmp_path):
    rep = load_script("reproduce")
    seen = {}

    class Capture:
        def run(self, label, argv, env=None):
            seen[label] = argv

    for task in ("ball", "rope"):
        rep.generate(Capture(), tmp_path, task, dict(rep.FULL))
    rep.generate(Capture(), tmp_path / "set", "roller", dict(rep.FULL, dense_n=600, dense_n_set=True))
    option = lambda label, name: seen[label][seen[label].index(name) + 1] if name in seen[label] else None
    assert [option("generate ball", o) for o in ("--dense-n", "--test-states", "--image-states")] == ["20000", None, None]
    assert [option("generate rope", o) for o in ("--dense-n", "--test-states", "--image-states", "--seen-states")] == \
        ["8000", "10", "20000", "4"]
    assert option("generate roller", "--dense-n") == "600"  # --dense-n on the command line applies to every task
    assert option("generate rope", "--states") is None  # the task's own count
    rep.generate(Capture(), tmp_path / "m600", "roller", dict(rep.FULL, states=600))
    rep.generate(Capture(), tmp_path / "m600", "ball", dict(rep.FULL, states=600))
    assert option("generate roller", "--states") == "600" and option("generate ball", "--states") is None
    assert option("generate roller", "--seen-states") is None  # one push a state: no seen-states references
    rep.generate(Capture(), tmp_path / "m128", "roller", dict(rep.FULL, states=128))
    assert (option("generate roller", "--states"), option("generate roller", "--seen-states")) == ("128", "4")


def test_the_full_run_adds_ndiv_codes_on_ball_only_and_methods_names_every_row(tmp_path):
    rep = load_script("reproduce")
    full = rep.planned_runs(tmp_path, ["ball", "rope"], rep.FULL["methods"].split(","), [0], rep.FULL["extra_rows"])
    assert [(task, row) for task, _, row, _ in full] == [("ball", "ndiv"), ("ball", "vae"), ("ball", "gan"),
                                                         ("ball", "ndiv+codes"), ("rope", "ndiv"), ("rope", "vae"),
                                                         ("rope", "gan")]  # ndiv first: the others may take its F
    named = rep.planned_runs(tmp_path, ["rope"], ["ndiv", "vae", "ndiv+codes"], [1, 2], {})
    assert [(run.name, seed) for _, run, _, seed in named] == [
        ("rope-ndiv-s1", 1), ("rope-ndiv-s2", 2),  # every ndiv fit first, then the other rows seed by seed:
        ("rope-vae-s1", 1), ("rope-ndiv+codes-s1", 1),  # seed 1's wait for no F beside seed 2's ndiv fit
        ("rope-vae-s2", 2), ("rope-ndiv+codes-s2", 2)]


def fake_run(tmp_path, name: str, dense: tuple[str, ...]):
    """(data folder, run folder): a run with one (empty) checkpoint and empty dense files `dense`."""
    data, run = tmp_path / "data", tmp_path / name
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "step_0000010.pt").write_bytes(b"")
    data.mkdir()
    for file in dense:
        (data / file).write_bytes(b"")
    return data, run


def test_both_evaluations_of_a_multi_state_run_are_resimulated_and_then_skipped(tmp_path):
    rep = load_script("reproduce")
    data, run = fake_run(tmp_path, "rope-ndiv-s0", ("dense.h5", "dense_seen.h5"))
    labels = []

    class Capture:
        def run(self, label, argv, env=None):
            labels.append(label)
            if label.startswith("resimulate"):  # what the two commands leave behind
                json.dump({"f_current": rep.current_of("rope"), "resimulated": {}}, open(argv[2], "w"))

    rep.evaluate(Capture(), data, "rope", run, dict(rep.FULL), 1)
    assert labels == ["evaluate rope-ndiv-s0", "resimulate rope-ndiv-s0", "evaluate rope-ndiv-s0 on seen states",
                      "resimulate rope-ndiv-s0 on seen states"]
    labels.clear()
    rep.evaluate(Capture(), data, "rope", run, dict(rep.FULL), 1)
    assert labels == []


def test_ndivs_roller_evaluation_asks_for_the_check_row_and_is_redone_without_it(tmp_path):
    rep = load_script("reproduce")
    data, run = fake_run(tmp_path, "roller-ndiv-s0", ("dense.h5",))
    calls, rows = [], {}

    class Capture:
        def run(self, label, argv, env=None):
            calls.append((label, argv))
            if label.startswith("resimulate"):
                json.dump({"f_current": "read", "resimulated": {}, "rows": rows}, open(argv[2], "w"))

    assert "roller" in rep.CHECK_TASKS
    rows.update({"ndiv": {}})  # an evaluation without the check row
    rep.evaluate(Capture(), data, "roller", run, dict(rep.FULL), 1, "ndiv")
    assert "--check" in calls[0][1]
    calls.clear()
    rep.evaluate(Capture(), data, "roller", run, dict(rep.FULL), 1, "ndiv")
    assert [label for label, _ in calls] == ["evaluate roller-ndiv-s0", "resimulate roller-ndiv-s0"]
    rows.update({"ndiv+check": {}})
    rep.evaluate(Capture(), data, "roller", run, dict(rep.FULL), 1, "ndiv")
    calls.clear()
    rep.evaluate(Capture(), data, "roller", run, dict(rep.FULL), 1, "ndiv")
    assert calls == []
    (tmp_path / "roller-vae-s0").mkdir()
    rep.evaluate(Capture(), data, "roller", tmp_path / "roller-vae-s0", dict(rep.FULL), 1, "vae")
    assert calls and all("--check" not in argv for _, argv in calls)


def test_ropes_planning_ranks_with_f_on_the_push_alone_and_is_redone_when_ranked_otherwise(tmp_path):
    rep = load_script("reproduce")
    data, run = fake_run(tmp_path, "rope-ndiv-s0", ("dense.h5",))
    (run / "eval.json").write_text("{}")
    calls = []

    class Capture:
        def run(self, label, argv, env=None):
            calls.append(argv)
            out = Path(argv[argv.index("--out") + 1])
            current = argv[argv.index("--f-current") + 1]
            out.write_text(json.dumps({"f_current": current, "f_plain": "--f-plain" in argv}))

    assert rep.PLANNING_F_PLAIN == ("rope",)
    (path,) = rep.planning(Capture(), tmp_path, data, [("rope", run, "ndiv", 0)], 1, None)
    assert "--f-plain" in calls[0] and calls[0][calls[0].index("--f-current") + 1] == "fitted"
    calls.clear()
    rep.planning(Capture(), tmp_path, data, [("rope", run, "ndiv", 0)], 1, None)
    assert calls == []  # newer than the evaluations and ranked as asked: kept
    path.write_text(json.dumps({"f_current": "fitted", "f_plain": False}))  # ranked with the four images' mean
    rep.planning(Capture(), tmp_path, data, [("rope", run, "ndiv", 0)], 1, None)
    assert len(calls) == 1 and "--f-plain" in calls[0]
    path.write_text(json.dumps({"f_plain": True}))  # F reading the rope off the image (f_current "read")
    rep.planning(Capture(), tmp_path, data, [("rope", run, "ndiv", 0)], 1, None)
    assert len(calls) == 2 and calls[1][calls[1].index("--f-current") + 1] == "fitted"
    (tmp_path / "roller-ndiv-s0").mkdir()
    (tmp_path / "roller-ndiv-s0" / "eval.json").write_text("{}")
    calls.clear()
    rep.planning(Capture(), tmp_path, data, [("roller", tmp_path / "roller-ndiv-s0", "ndiv", 0)], 1, None)
    assert len(calls) == 1 and "--f-plain" not in calls[0]
    calls.clear()  # --planning-goals: passed on, and a file of another count is redone
    rep.planning(Capture(), tmp_path, data, [("rope", run, "ndiv", 0)], 1, 10)
    assert len(calls) == 1 and calls[0][calls[0].index("--goals") + 1] == "10"


def test_the_training_states_curve_prints_each_ms_learned_rows_their_check_rows_and_train(tmp_path, capsys):
    curve = load_script("curve_training_states", SCRIPTS.parent / "benchmarks")
    cell = lambda v: {"mean": v, "std": 0.0, "count": 2}
    for m, jsd in ((32, 0.09), (600, 0.08)):
        rows = {"ndiv": {"jsd": cell(jsd), "outcome_validity": cell(0.7)}, "ndiv+check": {"jsd": cell(jsd - 0.01)},
                "ndiv+drs": {"jsd": cell(0.5)}, "vae": {"jsd": cell(0.2)}, "oracle": {"jsd": cell(0.02)},
                "train": {"jsd": cell(0.113)}}
        (tmp_path / f"m{m}" / "report").mkdir(parents=True)
        (tmp_path / f"m{m}" / "report" / "table1.json").write_text(json.dumps({"table": {"roller": rows}}))
    curve.main(["--task", "roller", "--states", "32,600", "--methods", "ndiv", "--out", str(tmp_path), "--table-only"])
    printed = capsys.readouterr().out.strip().splitlines()
    lines, last = printed[2:-1], json.loads(printed[-1])
    assert last["curve"]["600"]["ndiv+check"] == {"seeds": 2, "jsd": 0.07}
    assert set(last["curve"]["32"]) == {"ndiv", "ndiv+check", "train"}
    assert [line.split(" | ")[:4] for line in lines] == [
        ["| 32", "ndiv", "2", "0.09"], ["| 32", "ndiv+check", "2", "0.08"], ["| 32", "train", "2", "0.113"],
        ["| 600", "ndiv", "2", "0.08"], ["| 600", "ndiv+check", "2", "0.07"], ["| 600", "train", "2", "0.113"]]
    assert lines[0].split(" | ")[7] == "0.7" and lines[1].split(" | ")[7] == "–"  # a metric the row lacks


def test_a_failed_step_stops_the_steps_beside_it_at_once(tmp_path, capsys):
    import threading
    import time

    rep = load_script("reproduce")
    log = rep.Log(tmp_path, {})
    raised = {}

    def step(label, code):
        try:
            log.run(label, [sys.executable, "-c", code])
        except rep.Stopped:
            raised[label] = time.perf_counter()

    t0 = time.perf_counter()
    long = threading.Thread(target=step, args=("fit long", "import time; time.sleep(60)"))
    long.start()
    time.sleep(0.5)
    step("evaluate broken", "import sys; print('bad input', file=sys.stderr); sys.exit(3)")
    long.join(timeout=30)
    assert not long.is_alive() and raised["fit long"] - t0 < 30  # stopped, not waited for
    assert log.failed == "reproduce: error: evaluate broken failed (exit 3)"
    assert "bad input" in capsys.readouterr().err  # the failing step's own words come out at once
    step("report", "print('never')")  # nothing starts after a failure
    assert "report" in raised
    recorded = json.loads((tmp_path / "reproduce.json").read_text())["steps"]
    assert [(s["label"], s["rc"]) for s in recorded] == [("evaluate broken", 3)]  # the stopped step is not a failure


def test_reproduce_exits_with_one_error_line_when_a_step_fails(tmp_path):
    data = tmp_path / "runs" / "ball-ndiv-s0"
    data.mkdir(parents=True)
    (data / "config.json").write_text("{not json")  # a run folder the fit cannot resume
    argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--quick", "--out", str(tmp_path),
            "--methods", "ndiv", "--seeds", "0", "--steps", "3", "--ae-steps", "2", "--dense-n", "200",
            "--n-eval", "100", "--jobs", "1"]
    done = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("reproduce: error: fit ball-ndiv-s0 failed") and "resumes" in last, done.stderr
    assert "Traceback" not in done.stderr


def test_a_count_below_one_is_one_error_line_before_anything_runs(tmp_path):
    for option in ("--states", "--planning-goals"):
        argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--quick", "--out", str(tmp_path / "out"),
                option, "0"]
        done = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path)
        assert done.returncode != 0 and done.stderr.strip().splitlines() == [
            f"reproduce: error: {option} takes a positive count, got 0"], done.stderr
        assert not (tmp_path / "out").exists()


def test_rope_and_roller_baselines_take_the_f_of_their_seeds_ndiv_run_and_ball_trains_its_own(tmp_path):
    rep = load_script("reproduce")
    runs = rep.planned_runs(tmp_path, ["ball", "rope", "roller"], rep.FULL["methods"].split(","), [0, 1],
                            rep.FULL["extra_rows"])
    donors = {run.name: donor.name for run, donor in rep.f_donors(runs, rep.FULL).items()}
    assert donors == {f"{task}-{m}-s{s}": f"{task}-ndiv-s{s}" for task in ("rope", "roller") for m in ("vae", "gan")
                      for s in (0, 1)}  # ball's F reads the autoencoder's feature (f_encoder = shared): its own
    quick = rep.planned_runs(tmp_path, ["rope"], ["ndiv", "vae"], [0], {})
    assert rep.f_donors(quick, dict(rep.FULL, presets=False)) == {}  # the trainer's defaults: F has no own encoder

    calls = []

    class Capture:
        def run(self, label, argv, env=None):
            calls.append(argv)

    run = tmp_path / "runs" / "rope-vae-s0"
    rep.fit(Capture(), tmp_path, "rope", run, "vae", 0, rep.FULL, 1, tmp_path / "runs" / "rope-ndiv-s0")
    assert calls[-1][calls[-1].index("--f-from") + 1] == str(tmp_path / "runs" / "rope-ndiv-s0")
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")
    rep.fit(Capture(), tmp_path, "rope", run, "vae", 0, rep.FULL, 1, tmp_path / "runs" / "rope-ndiv-s0")
    assert "--resume" in calls[-1] and "--f-from" not in calls[-1]  # a resumed run keeps the F it took
