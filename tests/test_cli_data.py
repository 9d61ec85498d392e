"""ndiv-data: exit codes and one-line error messages, and the commands end to end."""
from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from ndiv_cli.common import run
from ndiv_cli.data import app


def call(argv, capsys):
    code = run(app, "ndiv-data", argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, message", [
    (["generate", "nope"], "unknown task 'nope'; known tasks: "),
    (["generate", "ball", "--n", "0"], "--n must be a positive number"),
    (["generate", "ball", "--n", "abc"], "Invalid value for '--n'"),
    (["generate", "ball", "--dense-n", "-3"], "--dense-n must be positive"),
    (["generate", "ball", "--image-size", "500"], "--image-size must lie in [16, 128]"),
    (["generate", "ball", "--seed", "-1"], "--seed must be non-negative"),
    (["generate", "ball", "--device", "tpu"], "device 'tpu' is not available"),
    (["generate", "ball", "--bogus"], "No such option: --bogus"),
    (["generate", "ball", "--cells", "shared"], "--cells is for the tasks with hidden cells (roller, rope), not ball"),
    (["generate", "rope", "--cells", "some"], "unknown cells 'some' (choose one of shared, per_state)"),
    (["info", "/no/such/file.h5"], "no such file: /no/such/file.h5"),
])
def test_bad_input_is_one_error_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = call(argv, capsys)
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ndiv-data: error: "), err
    assert message in lines[0]
    assert not (tmp_path / "data").exists()  # nothing written


def test_unwritable_output_is_refused_before_any_work(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = call(["generate", "ball", "--out", str(blocker)], capsys)
    assert code == 1 and "not a folder" in err and "Traceback" not in err


def test_foreign_and_corrupt_files(capsys, tmp_path, ball_dir):
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    for cmd in ("info", "validate", "preview"):
        code, _, err = call([cmd, str(text)], capsys)
        assert code == 1 and "not an ndiv dataset" in err and len(err.strip().splitlines()) == 1
    broken = tmp_path / "sparse.h5"
    shutil.copy(ball_dir / "sparse.h5", broken)
    shutil.copy(ball_dir / "sparse.json", tmp_path / "sparse.json")
    data = bytearray(broken.read_bytes())
    data[len(data) // 2] ^= 0x01
    broken.write_bytes(bytes(data))
    code, _, err = call(["validate", str(broken)], capsys)
    assert code == 1 and err.startswith("invalid: ") and "corrupt" in err


def test_generate_info_validate_preview(capsys, tmp_path):
    out = tmp_path / "ball"
    code, _, err = call(["generate", "ball", "--n", "50", "--dense-n", "80", "--out", str(out), "--image-size", "24"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["dense.h5", "dense.json", "sparse.h5", "sparse.json"]
    code, text, _ = call(["info", str(out / "dense.h5")], capsys)
    assert code == 0 and "kind dense" in text and "constraint  present: family annular_sectors" in text
    code, text, _ = call(["info", str(out / "sparse.h5")], capsys)
    assert "constraint  absent" in text and "train 45, val 5" in text
    code, text, _ = call(["validate", str(out / "sparse.h5")], capsys)
    assert code == 0 and text.startswith("valid: ")
    code, _, err = call(["preview", str(out / "dense.h5"), "--out", str(tmp_path / "p.png")], capsys)
    import cv2

    image = cv2.imread(str(tmp_path / "p.png"))
    assert code == 0 and image is not None and image.shape[0] > 200 and image.std() > 10
    code, text, _ = call(["tasks"], capsys)
    assert code == 0 and text.startswith("ball")


def test_installed_console_script(tmp_path):
    exe = shutil.which("ndiv-data") or str((__import__("pathlib").Path(sys.executable).parent / "ndiv-data"))
    done = subprocess.run([exe, "generate", "ball", "--n", "0"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 1
    assert done.stderr.strip() == "ndiv-data: error: --n must be a positive number of samples, got 0"
    assert "Warp" not in done.stdout + done.stderr
