"""swingjax/files.py and compile_cache.py: output checks, standard JSON, the cache's folder."""

import json
from pathlib import Path

import pytest

from swingjax import files
from swingjax.engine import compile_cache


def test_check_writable(tmp_path):
    a_file = tmp_path / "f.txt"
    a_file.write_text("keep")
    files.check_writable(tmp_path / "new" / "deeper" / "x.png", "--plot")       # folders get made
    files.check_writable(a_file, "--out", force=True)
    files.check_writable(tmp_path, "--out", folder=True)
    cases = [((a_file, "--out"), {}, "exists; pass --force"),
             ((a_file / "x.png", "--plot"), {}, "is a file, not a folder"),
             ((tmp_path, "--out"), {}, "is a folder, not a file"),
             ((a_file, "--out"), {"folder": True}, "is a file, not a folder"),
             ((tmp_path / "x.jpg", "--plot"), {"suffix": ".png"}, "expected a .png file name")]
    for args, kw, needle in cases:
        with pytest.raises(files.OutputError, match=needle) as e:
            files.check_writable(*args, **kw)
        assert str(e.value).startswith(args[1]) and "\n" not in str(e.value)
    assert a_file.read_text() == "keep"


def test_json_is_standard():
    text = files.dumps({"tau_s": float("inf"), "err": [float("nan"), 1.5], "n": 3})
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard {c}")) == \
        {"tau_s": None, "err": [None, 1.5], "n": 3}


def test_compile_cache_folder_and_switch():
    assert compile_cache.cache_dir({"HOME": "/h", "XDG_CACHE_HOME": "/c"}) == Path("/c/swingjax/jax")
    assert compile_cache.cache_dir({"SWINGJAX_COMPILE_CACHE": "/x/y"}) == Path("/x/y")
    env = {"SWINGJAX_COMPILE_CACHE": "off"}
    assert compile_cache.configure(env) is None and env["JAX_ENABLE_COMPILATION_CACHE"] == "false"
    env = {"SWINGJAX_COMPILE_CACHE": "/x/y"}
    assert compile_cache.configure(env) == Path("/x/y") and env["JAX_COMPILATION_CACHE_DIR"] == "/x/y"
    env = {"JAX_COMPILATION_CACHE_DIR": "/mine", "SWINGJAX_COMPILE_CACHE": "/x/y"}
    assert compile_cache.configure(env) == Path("/mine")      # the user's own setting wins
