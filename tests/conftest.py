"""Test configuration: hypothesis profiles and shared fixtures.

The ``ci`` profile (loaded when CI is set) is derandomized and has no deadline, so a CI
run is reproducible and never fails on a slow machine's timing.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
# The installed package's pytest plugin (entry point ``insfil``) may have imported an
# installed copy of our packages before this file ran: the tests are about this checkout.
for _name in [m for m in sys.modules if m.split(".")[0] in ("emulator", "firmware_model", "protocol")]:
    _file = getattr(sys.modules[_name], "__file__", None) or ""
    if _file and not Path(_file).resolve().is_relative_to(ROOT):
        del sys.modules[_name]

settings.register_profile(
    "ci", derandomize=True, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=100)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))

DATA = ROOT / "tests" / "data"


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _every_summary_validates(monkeypatch):
    """Every summary.json the test suite writes in-process is checked against the schema."""
    try:
        import emulator.run as run_mod
        from emulator.config.summary_schema import validate_summary
    except ImportError:  # pragma: no cover - the schema module is part of the package
        yield
        return
    original = run_mod.build_summary

    def checked(*args, **kwargs):
        summary = original(*args, **kwargs)
        validate_summary(summary)
        return summary

    monkeypatch.setattr(run_mod, "build_summary", checked)
    yield


class SharedRun:
    """One run of a bundled scenario, made once per session: its output directory (read
    only: a test that writes there copies it first, :meth:`copy_to`) and its summary (a
    fresh copy each time it is read, so no test sees another's edits)."""

    def __init__(self, out_dir: Path, summary: dict) -> None:
        self.out_dir = out_dir
        self._summary_json = json.dumps(summary)

    @property
    def summary(self) -> dict:
        return json.loads(self._summary_json)

    def copy_to(self, dest: Path) -> Path:
        shutil.copytree(self.out_dir, dest)
        return dest


def _run_summary(name: str, overrides: tuple[str, ...], seed: int | None, out: Path) -> dict:
    from emulator.run import run_scenario

    return run_scenario(name, list(overrides), seed=seed, out_dir=out).summary


_Key = tuple[str, tuple[str, ...], "int | None"]


class BundledRuns:
    """The bundled scenarios' runs shared across the session, one per (name, overrides):
    tests that run the same scenario with the same overrides (and seed) get the same run.

    A long run that a selected test marks with ``@pytest.mark.prefetch(name, *overrides, seed=None)``
    is started at the session's start in one worker process (forked then), so that it runs
    on the second core while the suite goes on on the first; the test that asks for it
    waits for it if it is not done yet."""

    def __init__(self, tmp_path_factory: pytest.TempPathFactory) -> None:
        self._tmp = tmp_path_factory
        self._runs: dict[_Key, SharedRun] = {}
        self._pending: dict[_Key, tuple[Path, Future[dict]]] = {}
        self._pool: ProcessPoolExecutor | None = None

    def prefetch(self, name: str, overrides: tuple[str, ...] | list[str] = (), seed: int | None = None) -> None:
        key = (name, tuple(overrides), seed)
        if key in self._runs or key in self._pending:
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(1)
        out = self._tmp.mktemp(f"shared-{name}")
        self._pending[key] = (out, self._pool.submit(_run_summary, *key, out))

    def __call__(self, name: str, overrides: tuple[str, ...] | list[str] = (), seed: int | None = None) -> SharedRun:
        key = (name, tuple(overrides), seed)
        if key in self._pending:
            from emulator.config.summary_schema import validate_summary

            out, future = self._pending.pop(key)
            summary = future.result()
            validate_summary(summary)  # made in the worker, outside _every_summary_validates
            self._runs[key] = SharedRun(out, summary)
        elif key not in self._runs:
            out = self._tmp.mktemp(f"shared-{name}")
            self._runs[key] = SharedRun(out, _run_summary(*key, out))
        return self._runs[key]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "prefetch(name, *overrides, seed=None): the test asks bundled_run for this run; start it at the session's start")


@pytest.fixture(scope="session")
def bundled_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BundledRuns]:
    """``bundled_run(name, overrides, seed=None)``: the session's one run of that scenario."""
    runs = BundledRuns(tmp_path_factory)
    yield runs
    runs.close()


@pytest.fixture(scope="session", autouse=True)
def _prefetch_marked_runs(request: pytest.FixtureRequest, bundled_run: BundledRuns) -> None:
    """Start every run a selected test marks with ``prefetch`` (see :class:`BundledRuns`).
    Not under pytest-xdist (``-n``): its workers have the other core, and each collects
    every test, so each would start every run; there a run is made when first asked."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    for item in request.session.items:
        for mark in item.iter_markers("prefetch"):
            bundled_run.prefetch(mark.args[0], mark.args[1:], mark.kwargs.get("seed"))


def _backend(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch, module, available: str,
             table: str, what: str) -> str:
    """The parametrized build for a test: "compiled" (skipped, saying why, where the
    extension is not built) or "pure" (the module's decision table set to "not built")."""
    if request.param == "compiled":
        if not getattr(module, available)():
            pytest.skip(f"{what} not built (INSFIL_PURE set, or no C compiler at install)")
    else:
        monkeypatch.setattr(module, table, [None])
    return request.param


@pytest.fixture(params=["compiled", "pure"])
def mcs51_backend(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run a test on both MCS-51 fast loops: the compiled one (``_fast.c``) and the
    pure-Python reference (as ``INSFIL_PURE=1`` selects it). Cores made with ``compiled=None``
    in the test take the parametrized one."""
    from emulator.hw.mcs51 import core

    return _backend(request, monkeypatch, core, "compiled_loop_available", "_FAST",
                    "the compiled MCS-51 loop is")


@pytest.fixture(params=["compiled", "pure"])
def arm7_backend(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run a test on both ARM7 cycle hooks: the compiled ones (``_hooks.c``) and the Python
    reference (as ``INSFIL_PURE=1`` selects it). Cores made with ``compiled=None`` take the
    parametrized one."""
    from emulator.hw.arm7 import core

    return _backend(request, monkeypatch, core, "compiled_hooks_available", "_HOOKS",
                    "the compiled ARM7 hooks are")
