"""Packaging: every package folder is installed, cli/ is namespaced, the halves stay apart."""
from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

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
    mods = imported_after("import ndiv_data, ndiv_data.io.reader, ndiv_data.build, ndiv_data.tasks, ndiv_data.preview")
    assert not {"torch", "jax", "tensorflow"} & mods


def test_ndiv_train_never_imports_warp():
    packages = [p.stem for p in (ROOT / "ndiv_train").glob("*.py") if p.stem != "__init__"]
    statement = "import ndiv_train" + "".join(f", ndiv_train.{m}" for m in packages)
    assert "warp" not in imported_after(statement)
