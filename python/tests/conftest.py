"""Shared fixtures: the repository root, the `amber` CLI the package is checked against, and the
shipped model and gait library.

The CLI is $AMBER_BIN, else target/debug/amber, else target/release/amber (`make test` builds
target/debug/amber first)."""

import json
import os
import pathlib
import subprocess

import pytest

import amber

ROOT = pathlib.Path(__file__).resolve().parents[2]


def amber_bin() -> str:
    env = os.environ.get("AMBER_BIN")
    if env:
        return env
    for p in [ROOT / "target" / "debug" / "amber", ROOT / "target" / "release" / "amber"]:
        if p.is_file():
            return str(p)
    pytest.skip("no amber binary: set AMBER_BIN or cargo build -p amber")


def cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run `amber ARGS` in the repository root."""
    r = subprocess.run([amber_bin(), *args], cwd=ROOT, capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(f"amber {' '.join(args)} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    return r


def cli_json(*args: str) -> dict:
    return json.loads(cli(*args).stdout)


@pytest.fixture(scope="session")
def root() -> pathlib.Path:
    return ROOT


@pytest.fixture(scope="session")
def model() -> amber.Model:
    return amber.Model.amber3m()


@pytest.fixture(scope="session")
def library(model) -> amber.GaitLibrary:
    return amber.GaitLibrary.load(ROOT / "gaits" / "amber3m.json", model)
