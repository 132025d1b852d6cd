"""What a user reads at 80 columns (issue 21): tables that wrap or stack instead of cutting cells, help texts that
print their brackets (no Rich markup swallowing ``[cluster]``), and the real command line in a pseudo-terminal."""

from __future__ import annotations

import io
import os
import pty
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import click
import pytest
import typer
from rich.console import Console

from conftest import ROOT, run_gameflight
from gameflight.cli.app import app
from gameflight.cli.tables import emit, table

GAMEFLIGHT = str(Path(sys.executable).with_name("gameflight"))


def _commands():
    group = typer.main.get_command(app)
    return sorted(group.commands.items())


def _flat(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize("name", [n for n, _ in _commands()])
def test_every_bracket_in_a_help_text_is_printed(name):
    """Each ``[...]`` in a command's or option's help text shows up in ``--help`` as written (before the fix
    ``pip install 'gameflight[cluster]'`` printed as ``pip install 'gameflight'``)."""
    cmd = dict(_commands())[name]
    texts = [cmd.help or ""] + [p.help or "" for p in cmd.params if isinstance(p, click.Option | click.Argument)]
    brackets = [b for t in texts for b in re.findall(r"\[[^\]\s]*\]", t)]
    r = run_gameflight(name, "--help", env={"COLUMNS": "80"})
    assert r.returncode == 0, r.stderr
    shown = _flat(r.stdout).replace("- ", "-")
    for b in brackets:
        assert b in shown, (name, b)


def test_the_campaign_help_names_the_cluster_extra():
    r = subprocess.run([GAMEFLIGHT, "campaign", "--help"], capture_output=True, text=True, env=_env(80))
    assert "pip install 'gameflight[cluster]'" in _flat(r.stdout)


@pytest.mark.parametrize("name", [n for n, _ in _commands()])
def test_help_at_80_columns_keeps_every_option_name_whole(name):
    """At 80 columns every option name is printed whole (no ``--true-hover-throttle,--hover...``) and no line is
    wider than the terminal."""
    cmd = dict(_commands())[name]
    r = subprocess.run([GAMEFLIGHT, name, "--help"], capture_output=True, text=True, env=_env(80))
    assert r.returncode == 0, r.stderr
    assert max(len(line) for line in r.stdout.splitlines()) <= 80
    assert "…" not in r.stdout  # a cut cell (Rich ellipsis)
    words = set(re.findall(r"--[a-z0-9-]+", r.stdout))
    for p in cmd.params:
        for opt in getattr(p, "opts", []) + getattr(p, "secondary_opts", []):
            if opt.startswith("--"):
                assert opt in words, (name, opt)


def _env(columns: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "NO_COLOR", "TERM")}
    return env | {"COLUMNS": str(columns), "LINES": "40", "TERM": "xterm"}


def _in_pty(args: list[str], columns: int = 80, timeout_s: float = 120.0) -> str:
    """What ``args`` prints on a pseudo-terminal ``columns`` wide (ANSI escapes removed)."""
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, columns, 0, 0))
    env = _env(columns)
    env.pop("COLUMNS")  # the terminal's own size, as a user's
    proc = subprocess.Popen(args, stdin=slave, stdout=slave, stderr=slave, env=env, cwd=ROOT, close_fds=True)
    os.close(slave)
    chunks = []
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # the child closed the terminal
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    text = b"".join(chunks).decode("utf-8", "replace")
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07", "", text)
    assert proc.returncode == 0, text
    # what stays on the screen: a carriage return overwrites its line; the transient progress bar is erased
    lines = [ln.split("\r")[-1] if ln.split("\r")[-1] else ln.replace("\r", "") for ln in text.split("\n")]
    return "\n".join(ln for ln in lines if "━" not in ln or ln[:1] in "┏┡┗┃│└┌├")  # a bar starts with its label


def _assert_readable(text: str, words: list[str]) -> None:
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 80, max(lines, key=len)
    assert "…" not in text
    tokens = set(re.split(r"[\s│┃|]+", text)) | set(re.split(r"[\s│┃|:]+", text))
    for phrase in words:  # each word whole (a header may wrap at its spaces, never inside a word)
        for w in phrase.split():
            assert w in tokens, (w, phrase, text)


def test_sitl_and_plan_summaries_in_an_80_column_terminal(tmp_path):
    text = _in_pty([GAMEFLIGHT, "sitl", "viviani"])
    _assert_readable(text, ["position error [6, 14] s", "max error (whole flight)", "time in saturation"])
    text = _in_pty([GAMEFLIGHT, "plan", "viviani", "-o", str(tmp_path / "v.npz")])
    _assert_readable(text, ["nominal body rates", "schedule file", str(tmp_path / "v.npz")])


@pytest.fixture
def short_dir():
    """A folder whose path fits an 80-column line (pytest's tmp_path under xdist is longer, and a path longer
    than the line wraps, as it must)."""
    path = Path(tempfile.mkdtemp(prefix="gfw"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.mark.slow
def test_report_of_two_logs_in_an_80_column_terminal(short_dir):
    tmp_path = short_dir
    for name in ("a", "b"):
        r = run_gameflight("sitl", "viviani", "--log", str(tmp_path / f"{name}.csv"))
        assert r.returncode == 0, r.stderr
    text = _in_pty([GAMEFLIGHT, "report", str(tmp_path / "a.csv"), str(tmp_path / "b.csv")])
    _assert_readable(text, ["saturated (s)", "max yaw (deg)", "scored window"])
    for name in ("a", "b"):
        assert f"{tmp_path / name}.csv (sitl)" in text
    assert (tmp_path / "a_report" / "errors.png").is_file() and (tmp_path / "b_report" / "errors.png").is_file()


def test_a_wide_table_is_stacked_at_80_columns_and_every_cell_is_whole():
    """A table whose words do not fit 80 columns side by side is printed one row a block: every header and cell
    whole; not on a terminal, ASCII borders and no escape codes."""
    heads = ["controller", "flights", "tracked", "success, 95 % CI", "P50 cm", "P95 cm", "P99 cm", "degraded",
             "diverged", "too far", "hover est."]  # fmt: skip
    cells = [
        "game_integral",
        "200",
        "83",
        "41.5 % [34.9, 48.4]",
        "128.31",
        "20321.50",
        "20321.50",
        "0",
        "0",
        "117",
        "0",
    ]
    buf = io.StringIO()
    con = Console(file=buf, width=80, highlight=False, markup=False)
    t = table("gameflight campaign: viviani_uncertain", heads, con)
    t.add_row(*cells)
    emit(con, t)
    text = buf.getvalue()
    _assert_readable(text, [])
    for h, c in zip(heads, cells):
        assert f"{h}: {c}" in text, (h, c, text)
    assert "\x1b[" not in text
    narrow = io.StringIO()
    con = Console(file=narrow, width=80, highlight=False, markup=False)
    t = table("fits", ["phase", "RMS error (m)", "saturated (s)"], con)
    t.add_row("tracking", "0.0002762", "0")
    emit(con, t)
    assert "saturated (s)" in narrow.getvalue() and "+--" in narrow.getvalue()  # side by side, ASCII borders
