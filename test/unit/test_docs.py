"""The documented commands stay true: every runnable block of README.md and docs/*.md is run.

A fenced block whose info string is ``bash runnable`` or ``python runnable`` is run as a
user would run it, with the environment's console scripts on PATH and a timeout each:

* ``bash``: ``bash -euo pipefail`` in a scratch directory holding a copy of ``config/`` (the
  documented paths are relative to the repository root) and two small bags at ``runs/id`` and
  ``runs/kin`` (the synthetic run of the analysis tests), standing for the bags a user records;
* ``python``: the environment's interpreter in an empty scratch directory, so that an example
  that only works from the repository root fails here.

Only cheap, offline blocks are marked (``reproduce --quick``, ``simulate``, ``analyze`` of a
small bag, the Python API example); the multi-process runs are the system tests'.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO
from synthetic_bags import synthetic_run, write_synthetic_bag

_BLOCK = re.compile(r"^```(bash|python) runnable[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)
_TIMEOUT = 180  # [s] per block (reproduce --quick takes ~10 s on a loaded 2-core machine)
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def runnable_blocks() -> list[tuple[str, str, str]]:
    """(id ``file:line``, language, text) of every runnable block of the documentation."""
    out = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for m in _BLOCK.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            out.append((f"{doc.relative_to(REPO)}:{line}", m.group(1), m.group(2)))
    return out


BLOCKS = runnable_blocks()


def test_the_documentation_marks_its_cheap_commands_runnable() -> None:
    kinds = {(lang, word) for _, lang, text in BLOCKS for word in ("reproduce", "simulate", "analyze", "import")
             if word in text}
    assert {("bash", "reproduce"), ("bash", "simulate"), ("bash", "analyze"), ("python", "import")} <= kinds, BLOCKS
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert "```bash\nscripts/demo.sh\n```" in readme and "```bash\nscripts/test.sh\n```" in readme


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("docs")
    shutil.copytree(REPO / "config", root / "config")
    write_synthetic_bag(root / "runs" / "id", synthetic_run(), custom={"label": "inverse_dynamics"})
    write_synthetic_bag(root / "runs" / "kin", synthetic_run(e=0.02), custom={"label": "kinematic"})
    return root


@pytest.mark.parametrize(("where", "lang", "text"), BLOCKS, ids=[b[0] for b in BLOCKS])
def test_runnable_block(where: str, lang: str, text: str, workdir: Path, tmp_path: Path) -> None:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "MPLBACKEND": "Agg"}
    if lang == "bash":
        argv, cwd = ["bash", "-euo", "pipefail", "-c", text], workdir
    else:
        argv, cwd = [sys.executable, "-c", text], tmp_path  # an empty directory: no config/ to lean on
    proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=_TIMEOUT, check=False)
    tail = proc.stdout[-2000:] + proc.stderr[-2000:]
    assert proc.returncode == 0, f"{where} exited {proc.returncode}:\n{text}\n{tail}"
