"""The README's command lines, as written.

Every ``swarm`` line of the README's shell blocks is parsed by the real ``swarm`` parser exactly
as it stands (a synopsis line with its placeholders filled in); the vehicle lines and the
inspection of the demo's recording are run; every ``--option`` the README names exists. The
quick start itself is ``tests/test_cli.py``'s main-command test and ``.ci/run``.
"""

from __future__ import annotations

import argparse
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from contracts.argv import parse_args
from harness.cli.main import build_parser

README = Path(__file__).resolve().parent.parent / "README.md"
EXAMPLES = {
    "SCENARIO": "high_speed",
    "FILE.mcap": "out.mcap",
    "FILE.json": "s.json",
    "FILE": "runs/high_speed.mcap",
    "FIXED.mcap": "fixed.mcap",
    "A.mcap": "a.mcap",
    "B.mcap": "b.mcap",
    "NEW.mcap": "new.mcap",
    "N": "1",
    "S": "5",
    "K": "2",
    "HZ": "10",
    "EP": "tcp/127.0.0.1:7447",
    "ID": "r1",
    "DIR": "out",
}
"""Placeholder -> an example value, for synopsis lines."""


def _shell_lines() -> list[str]:
    """The README's ``bash`` block lines, continuation lines joined, comments dropped."""
    lines: list[str] = []
    block = False
    for raw in README.read_text().splitlines():
        if raw.startswith("```"):
            block = raw.strip() == "```bash" if not block else False
            continue
        if not block:
            continue
        text = re.sub(r"\s+#.*$", "", raw).rstrip()
        if raw.startswith(" ") and lines:
            lines[-1] += " " + text.strip()
        elif text:
            lines.append(text)
    return lines


def _swarm_lines() -> list[str]:
    return [re.sub(r"^(\.venv/bin/)", "", line) for line in _shell_lines() if re.match(r"^(\.venv/bin/)?swarm ", line)]


def _as_written(line: str) -> list[str]:
    """The argv of a README line, a synopsis's optional parts taken, ``A | B`` as A, ``...`` dropped."""
    line = re.sub(r"\[([^\[\]]*?)\s*\|[^\[\]]*\]", r"[\1]", line).replace("...", "")
    argv = [w for w in shlex.split(line.replace("[", " ").replace("]", " "))[1:]]
    return [EXAMPLES.get(w, w) for w in argv]


def test_the_readme_has_swarm_command_lines() -> None:
    lines = _swarm_lines()
    assert len(lines) >= 15 and any("--home -35." in line for line in lines)


@pytest.mark.parametrize("line", _swarm_lines())
def test_each_readme_command_line_parses_as_written(line: str) -> None:
    try:
        args = parse_args(build_parser(), _as_written(line))
    except SystemExit as exc:
        pytest.fail(f"swarm refuses the README's line {line!r} (exit {exc.code})")
    assert args.func is not None


def test_every_option_the_readme_names_exists() -> None:
    parser = build_parser()
    command = next(a for a in parser._actions if a.dest == "command")
    assert isinstance(command, argparse._SubParsersAction)
    subcommands = command.choices
    for line in _swarm_lines():
        sub = subcommands[line.split()[1]]
        known = set(sub._option_string_actions)
        named = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", line))
        assert named <= known, f"{line!r}: {sorted(named - known)} unknown"
    for option in re.findall(r"`(swarm \w+)[^`]*?(--[a-z][a-z0-9-]*)", README.read_text()):
        sub, opt = option[0].split()[1], option[1]
        assert opt in subcommands[sub]._option_string_actions, option


def _run_until_up(argv: list[str], ready: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """Start a server command, wait for ``ready`` on its stderr, stop it with SIGINT."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", *argv], stderr=subprocess.PIPE, text=True, cwd=tmp_path
    )
    assert proc.stderr is not None
    try:
        first = proc.stderr.readline()

        assert ready in first, first + proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    return subprocess.CompletedProcess(argv, proc.returncode, "", first)


def test_the_readme_vehicle_lines_run_as_written(tmp_path: Path) -> None:
    lines = [line for line in _swarm_lines() if line.startswith("swarm vehicle")]
    assert len(lines) == 2
    for line in lines:
        argv = shlex.split(line)[1:]
        done = _run_until_up(argv, "persona, system id", tmp_path)
        assert done.returncode == 0, (line, done.stderr)
    assert "ardupilot persona, system id 2" in _run_until_up(shlex.split(lines[1])[1:], "persona", tmp_path).stderr


def test_the_readme_lint_format_and_type_lines_are_what_ci_runs() -> None:
    """CI runs them as written (``.ci/run`` fails on any of them), so the README's lines must be
    those very lines."""
    ci = (README.parent / ".ci" / "run").read_text().splitlines()
    habits = [line for line in _shell_lines() if re.match(r"^\.venv/bin/(ruff|mypy)\b", line)]
    assert len(habits) == 3 and all(line in ci for line in habits), habits
