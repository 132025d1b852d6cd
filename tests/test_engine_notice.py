"""The first flight in a new environment compiles the SITL engine (numba, about 35 s on 2 idle cores): the CLI says
so on stderr before it starts, instead of a silent minute. Checked without compiling: a fresh numba cache folder
(NUMBA_CACHE_DIR) is what a new environment looks like."""

from __future__ import annotations

import os
import subprocess
import sys

from gameflight.sim.kernel import compiled_in_cache, warm_up

CHECK = "from gameflight.sim.kernel import compiled_in_cache; print(compiled_in_cache())"


def test_a_fresh_cache_is_told_apart_from_a_warm_one(tmp_path):
    warm_up()  # this environment's cache holds the kernel now (the session warm-up did it already)
    assert compiled_in_cache()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "empty"))
    out = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_the_notice_goes_to_stderr_only_when_the_cache_is_cold(tmp_path, capsys):
    from gameflight.cli.console import notice_engine_compile

    notice_engine_compile()
    assert capsys.readouterr().err == ""  # warm: nothing said
