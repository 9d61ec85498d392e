"""What users type first: --version, -h on every command, shell completion."""
from __future__ import annotations

import subprocess
import sys

import pytest
import typer

from ndiv_cli.common import run, version
from ndiv_cli.data import app as data_app
from ndiv_cli.train import app as train_app

APPS = {"ndiv-data": data_app, "ndiv-train": train_app}


@pytest.mark.parametrize("prog", APPS)
def test_version(prog, capsys):
    assert run(APPS[prog], prog, ["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"{prog} {version()}"
    assert version().count(".") == 2


@pytest.mark.parametrize("prog", APPS)
def test_dash_h_is_help_on_every_command(prog, capsys):
    app = APPS[prog]
    commands = sorted(typer.main.get_command(app).commands)
    assert commands
    for argv in [["-h"]] + [[name, "-h"] for name in commands]:
        assert run(app, prog, argv) == 0, argv
        out = capsys.readouterr().out
        assert "Usage:" in out and "-h, --help" in out, argv


def test_completion_script_is_offered():
    done = subprocess.run([sys.executable, "-m", "ndiv_cli.train", "--show-completion", "bash"],
                          capture_output=True, text=True, env={"_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION": "1",
                                                               "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0 and "complete" in done.stdout
