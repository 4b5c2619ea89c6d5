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


def _script_fixture(name: str, relpath: str):
    """A session fixture giving the script at `relpath` as a module (scripts are not part of a package)."""

    def load():
        return _script_module(ROOT / relpath)

    load.__doc__ = f"{relpath} as a module."
    return pytest.fixture(scope="session", name=name)(load)


marks = _script_fixture("marks", "scripts/compare_marks.py")
window_means = _script_fixture("window_means", "scripts/window_means.py")
ship_records = _script_fixture("ship_records", "scripts/ship_records.py")
paper_claims = _script_fixture("paper_claims", "scripts/paper_claims.py")
best_policy = _script_fixture("best_policy", "scripts/best_policy.py")
trivial_check = _script_fixture("trivial_check", "scripts/trivial_check.py")
learnability_probe = _script_fixture("learnability_probe", "benchmarks/learnability_probe.py")


def _script_module(path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
