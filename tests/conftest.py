import contextlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def pytest_configure(config):
    # Tests share 2 cores with each other's processes; keep torch from oversubscribing them.
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared data folder not present at {SHARED}")
    return SHARED


@pytest.fixture
def lock_holder():
    """Another process holding a folder's `FolderLock`, as a running writer would: `with lock_holder(DIR) as pid:`."""

    @contextlib.contextmanager
    def hold(folder):
        code = f"import time; from shadowhand_env.files import FolderLock; FolderLock({str(folder)!r}).acquire(); "
        code += "print('held', flush=True); time.sleep(60)"
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
        try:
            assert holder.stdout.readline().strip() == "held"
            yield holder.pid
        finally:
            holder.kill()
            holder.wait()

    return hold


@pytest.fixture(scope="session")
def marks():
    """scripts/compare_marks.py as a module (a script, not part of a package)."""
    return _script_module(ROOT / "scripts" / "compare_marks.py")


@pytest.fixture(scope="session")
def window_means():
    """scripts/window_means.py as a module."""
    return _script_module(ROOT / "scripts" / "window_means.py")


@pytest.fixture(scope="session")
def ship_records():
    """scripts/ship_records.py as a module."""
    return _script_module(ROOT / "scripts" / "ship_records.py")


@pytest.fixture(scope="session")
def paper_claims():
    """scripts/paper_claims.py as a module."""
    return _script_module(ROOT / "scripts" / "paper_claims.py")


@pytest.fixture(scope="session")
def best_policy():
    """scripts/best_policy.py as a module."""
    return _script_module(ROOT / "scripts" / "best_policy.py")


@pytest.fixture(scope="session")
def trivial_check():
    """scripts/trivial_check.py as a module."""
    return _script_module(ROOT / "scripts" / "trivial_check.py")


@pytest.fixture(scope="session")
def learnability_probe():
    """benchmarks/learnability_probe.py as a module."""
    return _script_module(ROOT / "benchmarks" / "learnability_probe.py")


def _script_module(path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
