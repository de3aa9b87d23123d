"""The README's command blocks, run as written, show the numbers the README shows.

Every fenced block holding ``$ longreach …`` (or ``$ python …``) lines is run in order in
one scratch folder laid out like a checkout (``experiments/``, ``calibrations/``,
``examples/`` and ``../shared`` linked), so a later block may read what an earlier one
wrote. Every number in a block's shown output must appear in what its commands print
(to the digits the README shows). A block preceded by ``<!-- readme-test: skip REASON -->``
is not run (the reason says why: a run of many minutes, a robot); a command whose
arguments are placeholders (RUN, DATA, TRUTH.toml) makes the block illustrative, skipped
the same way, but only if the README says so.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
SKIP = re.compile(r"<!--\s*readme-test:\s*skip\s*(.*?)\s*-->")
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])")

pytestmark = pytest.mark.slow


@dataclass
class Block:
    line: int
    commands: list[str] = field(default_factory=list)
    shown: list[str] = field(default_factory=list)
    skip: str | None = None


def readme_blocks(text: str) -> list[Block]:
    blocks, current, pending_skip, continued = [], None, None, False
    for number, line in enumerate(text.splitlines(), 1):
        if current is None:
            m = SKIP.search(line)
            if m:
                pending_skip = m.group(1) or "marked in the README"
            elif line.startswith("```"):
                current, continued = Block(number, skip=pending_skip), False
                pending_skip = None
            elif line.strip():
                pending_skip = None if not line.startswith("<!--") else pending_skip
            continue
        if line.startswith("```"):
            if current.commands:
                blocks.append(current)
            current = None
            continue
        if continued:
            current.commands[-1] += " " + line.strip().rstrip("\\").strip()
            continued = line.rstrip().endswith("\\")
        elif line.startswith("$ "):
            current.commands.append(line[2:].rstrip().rstrip("\\").strip())
            continued = line.rstrip().endswith("\\")
        else:
            current.shown.append(line)
    return blocks


def _strip_comment(command: str) -> str:
    """The command without its trailing ``# remark`` (globs are left to the shell)."""
    return re.sub(r"\s{2,}#.*$", "", command)


def _digits(token: str) -> int:
    mantissa = token.lower().split("e")[0]
    return len(mantissa.split(".")[1]) if "." in mantissa else 0


def numbers_missing(shown: list[str], printed: str) -> list[str]:
    """The shown numbers that the printed text does not hold (to the shown digits)."""
    have = [float(t) for t in NUMBER.findall(printed.replace("−", "-"))]
    missing = []
    for token in NUMBER.findall("\n".join(shown).replace("−", "-")):
        value, tol = float(token), 0.5 * 10 ** -_digits(token) + 1e-12
        if "e" not in token.lower() and not any(abs(h - value) <= tol for h in have):
            missing.append(token)
    return missing


def test_the_parser_reads_commands_continuations_and_skips():
    text = "<!-- readme-test: skip a robot -->\n```\n$ longreach a \\\n    --b 1\nout 2.5\n```\n```\n$ x\n```\n"
    first, second = readme_blocks(text)
    assert first.commands == ["longreach a --b 1"] and first.shown == ["out 2.5"] and first.skip == "a robot"
    assert second.skip is None
    assert numbers_missing(["RMS 6.35 mm"], "rms 6.349 mm") == []
    assert numbers_missing(["RMS 6.36 mm"], "rms 6.349 mm") == ["6.36"]


@pytest.fixture(scope="module")
def checkout_like(tmp_path_factory, giraf):
    work = tmp_path_factory.mktemp("readme") / "longreach"
    work.mkdir()
    for name in ("experiments", "calibrations", "examples"):  # copies: a README command may write there
        shutil.copytree(ROOT / name, work / name, ignore=shutil.ignore_patterns("__pycache__"))
    (work.parent / "shared").symlink_to(giraf.parents[1])
    return work


BLOCKS = readme_blocks(README.read_text())


def test_the_readme_has_blocks_to_check():
    assert sum(b.skip is None for b in BLOCKS) >= 5


@pytest.mark.parametrize("block", BLOCKS, ids=[f"line{b.line}" for b in BLOCKS])
def test_readme_block_shows_what_its_commands_print(block, checkout_like):
    if block.skip:
        pytest.skip(f"README line {block.line}: {block.skip}")
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", "COLUMNS": "200"}
    printed = []
    for command in block.commands:
        r = subprocess.run(_strip_comment(command), shell=True, cwd=checkout_like, env=env,
                           capture_output=True, text=True, timeout=1200)
        assert r.returncode == 0, f"README line {block.line}: `{command}` failed: {r.stderr[-800:]}"
        printed.append(r.stdout)
    missing = numbers_missing(block.shown, "\n".join(printed))
    assert not missing, f"README line {block.line}: shown but not printed: {missing[:12]}"
