"""Every Python snippet of docs/loading.md and docs/exporting.md, and the plain-h5py one of specs/dataset.md, runs as written."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^#+ (.+?)$|^```python\n(.*?)^```", re.M | re.S)
# Makes every ndiv module unimportable, then runs the snippet and checks none slipped in.
NOTHING_OF_OURS = """
import sys
class _Refuse:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("ndiv_data", "ndiv_train", "ndiv_cli"):
            raise ImportError(f"{name} must not be needed by this snippet")
sys.meta_path.insert(0, _Refuse())
exec(compile(open(sys.argv[1]).read(), sys.argv[1], "exec"))
assert not [m for m in sys.modules if m.startswith("ndiv")], "an ndiv module was imported"
"""


def snippets(path: Path) -> list[tuple[str, str]]:
    """(heading, code) of each ```python block, under the heading it follows."""
    found, heading = [], ""
    for match in FENCE.finditer(path.read_text()):
        if match.group(1):
            heading = match.group(1).strip()
        else:
            found.append((heading, match.group(2)))
    return found


DOC = snippets(ROOT / "docs" / "loading.md") + snippets(ROOT / "docs" / "exporting.md")


@pytest.fixture(scope="module")
def workdir(ball_dir, tmp_path_factory):
    """A folder laid out as the docs assume: data/ball/{sparse,dense}.h5 with sidecars."""
    out = tmp_path_factory.mktemp("docs")
    shutil.copytree(ball_dir, out / "data" / "ball")
    return out


def run_snippet(code: str, cwd: Path, tmp: Path, prelude: str | None = None) -> subprocess.CompletedProcess:
    script = tmp / "snippet.py"
    script.write_text(code)
    env = dict(os.environ, HF_DATASETS_CACHE=str(tmp / "hf"), HF_HUB_OFFLINE="1", TF_CPP_MIN_LOG_LEVEL="2")
    args = [sys.executable, "-c", prelude, str(script)] if prelude else [sys.executable, str(script)]
    if prelude:
        env.pop("PYTHONPATH", None)
    else:
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=240)


def test_every_framework_has_a_snippet():
    headings = {h for h, _ in DOC}
    assert {"NumPy", "PyTorch", "JAX", "TensorFlow", "Hugging Face `datasets`"} <= headings


@pytest.mark.parametrize("heading, code", DOC, ids=[h for h, _ in DOC])
def test_doc_snippet_runs(heading, code, workdir, tmp_path):
    done = run_snippet(code, workdir, tmp_path)
    assert done.returncode == 0, f"{heading}:\n{done.stderr[-3000:]}"


def test_plain_h5py_snippet_of_the_spec_runs_with_nothing_of_ours(workdir, tmp_path):
    spec = snippets(ROOT / "specs" / "dataset.md")
    plain = [code for heading, code in spec if heading == "Reading with plain h5py"]
    assert len(plain) == 1, "specs/dataset.md needs one python snippet under 'Reading with plain h5py'"
    done = run_snippet(plain[0], workdir, tmp_path, prelude=NOTHING_OF_OURS)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "ball" in done.stdout
