"""Packaging: every package folder is installed, cli/ is namespaced, the halves stay apart, the layers one-way."""
from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

from tests.import_graph import cycles, import_graph, project_modules, reachable

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_and_cli_is_namespaced():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = set()
    for top in ("ndiv_data", "ndiv_train", "cli"):
        for init in (ROOT / top).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT).parts
            found.add(".".join(("ndiv_cli",) + parts[1:] if parts[0] == "cli" else parts))
    assert found == listed
    assert config["package-dir"] == {"ndiv_cli": "cli"} and "cli" not in listed


def imported_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(m.split('.')[0] for m in sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    return set(out.stdout.split())


def test_ndiv_data_never_imports_torch():
    mods = imported_after("import ndiv_data, ndiv_data.io.reader, ndiv_data.generate, ndiv_data.tasks, ndiv_data.preview")
    assert not {"torch", "jax", "tensorflow"} & mods


def test_ndiv_train_never_imports_warp():
    modules = sorted(m for m in project_modules() if m.startswith("ndiv_train"))
    assert "warp" not in imported_after("import " + ", ".join(modules))


def test_no_module_import_cycle():
    assert cycles(import_graph()) == []


def test_the_file_format_never_imports_the_pipeline():
    graph = import_graph()
    pipeline = ("ndiv_data.generate", "ndiv_data.rejection", "ndiv_data.merge", "ndiv_data.tasks", "ndiv_data.sim")
    for module in (m for m in graph if m.startswith("ndiv_data.io")):
        bad = sorted(m for m in reachable(graph, module) if m.startswith(pipeline))
        assert not bad, f"{module} imports {bad}"


def test_training_never_imports_sampling_or_evaluation():
    graph = import_graph()
    for module in (m for m in graph if m.startswith(("ndiv_train.train", "ndiv_train.models"))):
        bad = sorted(m for m in reachable(graph, module) if m.startswith(("ndiv_train.evaluation", "ndiv_train.sample")))
        assert not bad, f"{module} imports {bad}"


def test_the_import_walk_sees_cycles_and_local_imports():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]] and reachable(graph, "d") == {"a", "b", "c"}
    # the real graph holds a function-local import (cli commands import the packages inside the command)
    assert "ndiv_data.generate" in import_graph()["ndiv_cli.data"]
