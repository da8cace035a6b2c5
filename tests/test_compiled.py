"""Compiled kernels: cached per machine, and recompiled when any kernel module changes (numba's
own cache would keep a kernel's stale copy of another module's edited kernel)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from snake_mj.core import compiled

PACKAGE = Path(compiled.__file__).resolve().parents[1]


def test_status_names_what_runs():
    assert compiled.status().startswith("compiled kernels (numba ") == compiled.enabled()


def test_the_stamp_covers_the_kernel_modules(tmp_path):
    stamp = compiled.package_stamp()
    assert isinstance(stamp, bytes) and len(stamp) == 32
    assert b"njit" in (PACKAGE / "control" / "guidance.py").read_bytes()   # a stamped module


@pytest.mark.skipif(not compiled.enabled(), reason="numba is not available")
def test_an_edited_callee_recompiles_its_caller(tmp_path):
    pkg = tmp_path / "snake_mj"
    shutil.copytree(PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    callee, caller = pkg / "core" / "_callee.py", pkg / "core" / "_caller.py"
    callee.write_text("from snake_mj.core.compiled import njit\n\n\n@njit\ndef f():\n"
                      "    return 1.0\n")
    caller.write_text("from snake_mj.core._callee import f\nfrom snake_mj.core.compiled import "
                      "njit\n\n\n@njit\ndef g():\n    return f() + 1.0\n")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "SNAKE_MJ_NO_JIT")}
    env["PYTHONPATH"] = str(tmp_path)
    code = "from snake_mj.core._caller import g; print(g())"

    def run() -> str:
        done = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path,
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    assert run() == "2.0"
    assert list((pkg / "core" / "__pycache__").glob("_caller.g-*.nbi")), "not cached in-tree"
    assert run() == "2.0"                                    # from the cache
    callee.write_text(callee.read_text().replace("return 1.0", "return 5.0"))
    assert run() == "6.0"                                    # the caller saw the edit


def test_the_cli_says_when_a_run_compiled_kernels(monkeypatch, capsys):
    from types import SimpleNamespace

    from snake_mj import cli
    from snake_mj.core import compiled
    monkeypatch.setattr(compiled, "compile_seconds", lambda: 7.5)
    cli._compile_note(SimpleNamespace(quiet=False))
    assert "7.5 s of this run went to compiling kernels" in capsys.readouterr().err
    monkeypatch.setattr(compiled, "compile_seconds", lambda: 0.4)
    cli._compile_note(SimpleNamespace(quiet=False))
    assert capsys.readouterr().err == ""


@pytest.mark.skipif(not compiled.enabled(), reason="numba is not available")
def test_only_numba_compiling_counts_not_a_slow_cache_load():
    """A warm-up that takes long without compiling (a cache load on a machine busy with another
    process of the checkout took 2.2 s, over the CLI's 2 s) is no compilation: the seconds the
    CLI's note reads do not move. A kernel compiled now is counted, with its name."""
    import time

    before = compiled.compile_seconds()
    assert compiled.warm("test: a slow cache load", lambda: time.sleep(0.2)) >= 0.2
    assert compiled.compiled_during_warm()["test: a slow cache load"] == 0.0
    assert compiled.compile_seconds() == before

    import numba

    @numba.njit(cache=False)   # never cached: compiled by this test, every time
    def fresh(x):
        return x * 3.0 + 1.0

    t0 = compiled.compile_seconds()
    assert compiled.warm("test: a fresh kernel", lambda: fresh(2.0)) > 0
    spent = compiled.compile_seconds() - t0
    assert spent > 0 and compiled.compiled_during_warm()["test: a fresh kernel"] == spent
    assert compiled.compiled_kernels()[-1].endswith("fresh")


# -- parameter sets by name (compiled.params, pack, unpack, indices) ---------------------------

Gains = compiled.params("Gains", ("k_a", "k_b", "k_c"))


@compiled.njit
def _read_by_name(vector):
    p = compiled.unpack(Gains, vector)
    return p.k_a, p.k_b, p.k_c


@compiled.njit
def _read_whole(vector):
    return compiled.unpack(Gains, vector)


def test_a_parameter_set_crosses_into_a_kernel_by_name():
    """Built by keyword, packed in its field order, unpacked by the same class: each name reads
    its own value whatever order the caller wrote them in."""
    p = Gains(k_c=3.0, k_a=1.0, k_b=2.0)
    assert list(compiled.pack(p)) == [1.0, 2.0, 3.0]
    assert _read_by_name(compiled.pack(p)) == (1.0, 2.0, 3.0)
    assert tuple(_read_whole(compiled.pack(p))) == tuple(p)
    with pytest.raises(TypeError):
        Gains(k_a=1.0, k_b=2.0)                         # a gain left out
    with pytest.raises(TypeError):
        Gains(k_a=1.0, k_b=2.0, k_c=3.0, k_d=4.0)       # one not declared


def test_a_name_that_is_not_declared_does_not_compile():
    @compiled.njit
    def misspelt(vector):
        return compiled.unpack(Gains, vector).k_d

    with pytest.raises(Exception, match="k_d"):     # numba's TypingError / AttributeError
        misspelt(compiled.pack(Gains(1.0, 2.0, 3.0)))


def test_indices_name_the_rows():
    rows = compiled.indices("Rows", ("lambda", "pt_ref", "z1"))
    assert (rows.lambda_, rows.pt_ref, rows.z1) == (0, 1, 2)


@pytest.mark.skipif(not compiled.enabled(), reason="numba is not available")
def test_warmup_command_says_what_it_did(capsys):
    """`snake-mj warmup` runs every configuration of WARMUPS and prints each with its time and
    what compiled; in this session the kernels are ready (conftest ran the same warm-up), so it
    compiles nothing. A plant that is not one is exit 2 naming the flag and the choices."""
    from snake_mj.cli import main
    from snake_mj.simulation.warmup import WARMUPS
    assert main(["warmup"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(compiled.status() + "; cache: ")
    for plant, what, _, _ in WARMUPS:
        assert any(line.split()[:1] == [plant] and what in line and " s  " in line for line in out), what
    assert out[-1].startswith(f"{len(WARMUPS)} runs in ") and "0.0 s of it compiling" in out[-1]
    assert main(["warmup", "--plant", "mujoco"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith(
        f"{sum(p == 'mujoco' for p, *_ in WARMUPS)} runs in ")
    assert main(["warmup", "--plant", "lunar"]) == 2
    err = capsys.readouterr().err
    assert "--plant" in err and "'lunar'" in err and "'simplified', 'mujoco'" in err
