"""A task from another package: docs/tasks-from-packages.md's package, installed with pip, used end to end.

The package's files are taken from the page itself (each fenced block whose first line names its
path), installed with `pip install --target` into a temporary folder, and every command runs in a
fresh interpreter with that folder on its path, as after a `pip install` of the package.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from ndiv_data.errors import NdivError

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "tasks-from-packages.md"
BLOCK = re.compile(r"^```(?:toml|python)\n# (ndiv-slide/\S+)\n(.*?)^```", re.M | re.S)


def package_files() -> dict[str, str]:
    return {path: body for path, body in BLOCK.findall(PAGE.read_text())}


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """(environment with the installed package, work folder)."""
    root = tmp_path_factory.mktemp("plugin")
    for rel, body in package_files().items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(body)
    site = root / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                           "--disable-pip-version-check", "--no-cache-dir", "--target", str(site),
                           str(root / "ndiv-slide")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert list(site.glob("ndiv_slide-*.dist-info/entry_points.txt")), "pip wrote no entry points"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    return env, root


def run(env, cwd, *args) -> str:
    done = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, cwd=cwd)
    assert done.returncode == 0, f"{args}: {done.stdout}{done.stderr}"
    return done.stdout + done.stderr


def test_the_page_holds_the_whole_package():
    assert set(package_files()) == {"ndiv-slide/pyproject.toml", "ndiv-slide/ndiv_slide/__init__.py",
                                    "ndiv-slide/ndiv_slide/task.py"}


def test_an_installed_task_works_everywhere_a_built_in_does(plugin):
    env, root = plugin
    data, runs = root / "data" / "slide", root / "runs" / "slide"
    listed = run(env, root, "-m", "ndiv_cli.data", "tasks")
    assert [line.split()[0] for line in listed.splitlines()] == ["ball", "roller", "rope", "slide"]
    run(env, root, "-m", "ndiv_cli.data", "generate", "slide", "--n", "300", "--dense-n", "600", "--states", "3",
        "--test-states", "2", "--image-size", "32", "--workers", "2", "--seen-states", "1", "--out", str(data))
    for kind in ("sparse", "dense", "dense_seen"):
        assert "valid:" in run(env, root, "-m", "ndiv_cli.data", "validate", str(data / f"{kind}.h5"))
    with h5py.File(data / "dense.h5") as f:
        assert f.attrs["task"] == "slide" and f["action"].shape == (1200, 2)
        low = f["constraint/params/low"][()]
        assert np.all(f["constraint/component"][()] >= 0) and low.shape == (2, 2, 2)
    run(env, root, "-m", "ndiv_cli.data", "preview", str(data / "dense.h5"), "--out", str(root / "p.png"))
    assert (root / "p.png").stat().st_size > 1000
    run(env, root, "-m", "ndiv_cli.train", "fit", "--data", str(data / "sparse.h5"), "--out", str(runs),
        "--steps", "4", "--ae-steps", "2", "--quiet", "--set", "hidden=16")
    run(env, root, "-m", "ndiv_cli.train", "evaluate", "--run", str(runs), "--dense", str(data / "dense.h5"),
        "--n", "200")
    out = run(env, root, str(ROOT / "scripts" / "resimulate.py"), str(runs / "eval.json"), "--max-actions", "100")
    assert "outcome validity" in out
    ev = json.loads((runs / "eval.json").read_text())
    assert ev["resimulated"]["max_actions"] == 100


def test_without_the_package_the_task_is_unknown(plugin):
    _, root = plugin
    done = subprocess.run([sys.executable, "-m", "ndiv_cli.data", "generate", "slide", "--out", str(root / "x")],
                          capture_output=True, text=True)
    assert done.returncode == 1 and "unknown task 'slide'" in done.stderr and "Traceback" not in done.stderr


def installed(site: Path, name: str, value: str, module: str | None = None, source: str = "") -> None:
    """An installed distribution in `site`, as pip lays one out: its code and a .dist-info with entry points."""
    if module:
        (site / f"{module}.py").write_text(source)
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[ndiv.tasks]\n{value}\n")


@pytest.mark.parametrize("entry, source, message", [
    ("broken = nd_broken:Task", "raise ImportError('no module named warp2')", "failed to load: ImportError"),
    ("wrong = nd_wrong:Wrong", "from ndiv_data.tasks.ball import BallTask as Wrong", "names itself 'ball'"),
    ("plain = nd_plain:Plain", "class Plain: name = 'plain'", "not a subclass"),
])
def test_a_bad_package_fails_in_one_line_for_its_task_only(tmp_path, monkeypatch, entry, source, message):
    from ndiv_data import tasks

    module = entry.split("= ")[1].split(":")[0]
    installed(tmp_path, module.replace("_", "-"), entry, module, source)
    monkeypatch.syspath_prepend(str(tmp_path))
    tasks._load.cache_clear()
    name = entry.split(" =")[0]
    assert name in tasks.task_names()
    with pytest.raises(NdivError, match=message):
        tasks.get_task(name)
    assert tasks.get_task("ball").name == "ball"  # the other tasks are unaffected
    tasks._load.cache_clear()


def test_a_package_cannot_take_a_built_in_name(tmp_path, monkeypatch):
    from ndiv_data import tasks

    installed(tmp_path, "nd-shadow", "ball = nd_shadow:Shadow", "nd_shadow", "raise RuntimeError('loaded')")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert tasks.task_class("ball") is tasks.BUILTIN["ball"] and tasks.task_names().count("ball") == 1
