"""The package's command lines as a user meets them: `--help` and `--version` work, and the
training command line describes itself without PyTorch installed."""

import subprocess
import sys

import pytest

# Runs a module's command line with torch made unimportable (as on a machine without the
# `train` extra): `import torch` raises ImportError.
NO_TORCH = "import sys, runpy; sys.modules['torch'] = None; sys.argv = {argv!r}; runpy.run_module({mod!r}, run_name='__main__')"


def _run(mod: str, *args: str, block_torch: bool = False) -> subprocess.CompletedProcess:
    if block_torch:
        cmd = [sys.executable, "-c", NO_TORCH.format(argv=[mod, *args], mod=mod)]
    else:
        cmd = [sys.executable, "-m", mod, *args]
    return subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("sub", [[], ["train"], ["calibrate"], ["export"], ["ship"]])
def test_train_help_without_torch(sub):
    r = _run("cofree.train", *sub, "--help", block_torch=True)
    assert r.returncode == 0, r.stderr
    assert "usage:" in r.stdout


def test_train_without_torch_says_what_is_missing():
    r = _run("cofree.train", "train", "--data", "nowhere", "--out", "nowhere", block_torch=True)
    assert r.returncode == 2
    assert "needs torch" in r.stderr and "cofree-py[train]" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("mod", ["cofree.datagen", "cofree.posttrain", "cofree.train", "cofree.vla_demo"])
def test_version(mod):
    from importlib.metadata import version

    r = _run(mod, "--version")
    assert r.returncode == 0, r.stderr
    assert version("cofree-py") in r.stdout
