"""The README is tested: every ```python block and every ``$ `` command of README.md runs,
as written, in a clean checkout (a copy of the tracked files in a temporary directory,
so no ``../shared`` beside it and nothing untracked).

A block opts out with an HTML comment on the line before it (blank lines between are
fine), which the rendered README does not show and which must give a reason::

    <!-- readme-test: skip (needs real Crazyflies) -->

Python blocks run as scripts (``python block.py``), so a snippet that only works in a
REPL fails here as it would for a user; ``$ `` commands run in ``bash`` (a trailing
backslash continues a command; the lines after a command up to the next one are its
shown output, not checked). Each must exit 0. Running them is slow (they fly), so these
tests carry the ``slow`` marker (tests/conftest.py); the extractor's own tests are quick.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
SKIP = re.compile(r"<!--\s*readme-test:\s*skip\s*\((?P<reason>[^)]+)\)\s*-->")
FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*)$")
#: seconds one block may take (a benchmark snippet flies for a while on 2 cores)
TIMEOUT_S = 900


@dataclass(frozen=True)
class Block:
    """One runnable piece of the README: ``kind`` "python" (a fenced block) or "command"
    (a ``$ `` line), its ``code``, the 1-based ``line`` it starts on, and ``skip``, the
    opt-out reason ('' to run it)."""

    kind: str
    code: str
    line: int
    skip: str = ""

    @property
    def id(self) -> str:
        """A short test id: kind, line and the start of the code."""
        head = self.code.strip().splitlines()[0] if self.code.strip() else ""
        return f"{self.kind}-L{self.line}-{re.sub(r'[^A-Za-z0-9_.-]+', '_', head)[:40]}"


def _commands(body: list[str], first_line: int, skip: str) -> list[Block]:
    """The ``$ `` commands of a fenced block's lines (continuations joined)."""
    out: list[Block] = []
    i = 0
    while i < len(body):
        text = body[i].strip()
        if text.startswith("$ "):
            start = i
            cmd = text[2:]
            while cmd.endswith("\\") and i + 1 < len(body):
                i += 1
                cmd = cmd[:-1].rstrip() + " " + body[i].strip()
            out.append(Block("command", cmd, first_line + start, skip))
        i += 1
    return out


def extract(markdown: str) -> list[Block]:
    """Every python block and ``$ `` command of ``markdown``, in order (module docstring)."""
    lines = markdown.splitlines()
    blocks: list[Block] = []
    pending_skip = ""
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if m is None:
            s = SKIP.search(lines[i])
            if s is not None:
                pending_skip = s.group("reason").strip()
            elif lines[i].strip():
                pending_skip = ""  # the comment belongs to the very next block only
            i += 1
            continue
        fence, indent = m.group("fence"), len(m.group("indent"))
        lang = (m.group("info").strip().split() or [""])[0].lower()
        body: list[str] = []
        j = i + 1
        while j < len(lines):
            close = FENCE.match(lines[j])
            if close and close.group("fence").startswith(fence) and not close.group("info"):
                break
            body.append(lines[j][indent:] if lines[j][:indent].isspace() else lines[j])
            j += 1
        if lang in ("python", "py"):
            blocks.append(Block("python", "\n".join(body) + "\n", i + 2, pending_skip))
        else:
            blocks.extend(_commands(body, i + 2, pending_skip))
        pending_skip = ""
        i = j + 1
    return blocks


def clean_checkout(dest: Path) -> Path:
    """Copy the tracked files of this repository (as they are in the work tree) to
    ``dest``: a checkout without ``../shared`` and without untracked files."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")  # fmt: skip
    for f in filter(None, files):
        src = ROOT / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)
    return dest


def _blocks() -> list[Block]:
    return extract(README.read_text()) if README.exists() else []


# ------------------------------------------------------------------------------ quick
def test_the_extractor_finds_blocks_commands_and_opt_outs():
    md = "\n".join([
        "# t", "```python", "print(1)", "```", "text", "<!-- readme-test: skip (hardware) -->",
        "", "```bash", "$ mapf-envs fly \\", "    --fleet f.yaml", "output line", "$ ls", "```",
        "```text", "$ echo hi", "```", "  ```python", "  x = 1", "  ```",
        "<!-- readme-test: skip (no) -->", "words", "```python", "y = 2", "```",
    ])  # fmt: skip
    b = extract(md)
    assert [(x.kind, x.code.strip(), x.skip) for x in b] == [
        ("python", "print(1)", ""),
        ("command", "mapf-envs fly --fleet f.yaml", "hardware"),
        ("command", "ls", "hardware"),
        ("command", "echo hi", ""),
        ("python", "x = 1", ""),
        ("python", "y = 2", ""),  # prose between a comment and a block cancels the opt-out
    ]
    assert b[0].line == 3 and b[1].line == 9


def test_the_readme_has_runnable_blocks():
    blocks = _blocks()
    assert any(b.kind == "python" for b in blocks)
    assert any(b.kind == "command" for b in blocks)


# ------------------------------------------------------------------------------ slow
@pytest.fixture(scope="module")
def checkout(tmp_path_factory) -> Path:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("the README test copies the git-tracked files: needs git and a checkout")
    return clean_checkout(tmp_path_factory.mktemp("readme") / "mapf-envs")


@pytest.mark.parametrize("block", _blocks(), ids=lambda b: b.id)
def test_readme_block(block: Block, checkout: Path, tmp_path: Path):
    if block.skip:
        pytest.skip(f"README opt-out: {block.skip}")
    env = {**os.environ, "PYTHONPATH": str(checkout), "MPLBACKEND": "Agg"}
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    if block.kind == "python":
        script = tmp_path / f"readme_L{block.line}.py"
        script.write_text(block.code)
        argv = [sys.executable, str(script)]
    else:
        argv = ["bash", "-c", block.code]
    p = subprocess.run(argv, cwd=checkout, env=env, capture_output=True, text=True,
                       timeout=TIMEOUT_S)  # fmt: skip
    tail = (p.stdout[-1500:] + "\n" + p.stderr[-2500:]).strip()
    assert p.returncode == 0, f"README line {block.line} exited {p.returncode}:\n{tail}"
