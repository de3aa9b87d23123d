"""Every command's --help: an example naming the command, the panel it sits in, rich-safe
texts (a TOML table name such as [plant] survives rendering), plain metavars, completion."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from longreach.cli import app
from longreach.cli.help import EXAMPLES, PANELS


def _commands():
    group = typer.main.get_command(app)
    for name, cmd in group.commands.items():
        if getattr(cmd, "commands", None):  # a sub-app (simulate)
            for sub in cmd.commands:
                yield f"{name} {sub}"
        else:
            yield name


COMMANDS = sorted(_commands())


def _help(label: str) -> str:
    r = CliRunner().invoke(app, [*label.split(), "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    return r.output


@pytest.mark.parametrize("label", COMMANDS)
def test_every_help_shows_an_example_of_its_own_command(label):
    text = _help(label)
    assert f"Example: longreach {label}" in " ".join(text.split())
    options = [line for line in text.splitlines() if re.match(r"│\s*\*?\s+--", line)]
    assert options and not any("list[" in line for line in options)  # PATH…, not <list[Path]>


def test_every_command_has_an_example_and_a_panel():
    assert set(COMMANDS) == set(EXAMPLES)
    tops = {label.split()[0] for label in COMMANDS}
    assert tops == {name for names in PANELS.values() for name in names}
    text = _help("")
    for title in PANELS:
        assert title in text


def test_toml_table_names_in_help_survive_rich_rendering():
    assert "[plant]" in _help("run-grid")  # the --option help names the truth's [plant] table


def test_shell_completion_is_offered():
    text = _help("")
    assert "--install-completion" in text
    # --show-completion takes no value: it detects the shell from its parent processes, so bash
    # runs it (a suite started by no shell — a background job's, a CI runner's — detected none:
    # "Shell  not supported.")
    env = {**os.environ, "SHELL": "/bin/bash"}
    r = subprocess.run(["bash", "-c", f"'{sys.executable}' -m longreach --show-completion; exit $?"],
                       capture_output=True, text=True, env=env, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    assert "complete -o default -F" in r.stdout and "COMPREPLY" in r.stdout  # a bash completion script


def test_a_shipped_truth_named_bare_is_found_by_simulate(tmp_path):
    out = tmp_path / "d.csv"
    r = CliRunner().invoke(app, ["simulate", "deflection", "hidden_shoulder", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    assert out.is_file()
    r = CliRunner().invoke(app, ["simulate", "deflection", "no_such_truth", "--out", str(tmp_path / "e.csv")])
    assert r.exit_code == 2 and "no_such_truth" in r.output  # a bare name that is not shipped: one line
