"""The compiled extension modules (setup.py): found where pip put them, and why not if not.

``pip install .`` builds them into the installed copy; ``pip install -e .`` next to their
sources. A program run from a source checkout (``python -m emulator.cli``, the tests, which
import the checkout) then finds no extension beside the sources: it takes the installed
copy's build of the same module, so the checkout runs compiled too. Nothing is printed
here; :func:`notices` gives the one line per extension that a command prints (unless
``--quiet``) where one could not be loaded and the Python code ran instead.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.metadata
import importlib.util
import os
from types import ModuleType

__all__ = ["load_extension", "notices", "pure_requested"]

_NOTICES: dict[str, str] = {}


def pure_requested() -> bool:
    """``INSFIL_PURE`` is set (to anything but empty or 0): the Python code is asked for."""
    return os.environ.get("INSFIL_PURE", "") not in ("", "0")


def load_extension(name: str, what: str) -> ModuleType | None:
    """The compiled module ``name`` (e.g. ``emulator.hw.mcs51._fast``), or None: when
    ``INSFIL_PURE`` asks for the Python code, or when it is not built (then :func:`notices`
    says so, naming ``what``)."""
    if pure_requested():
        return None
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        first = exc
    mod = _from_installed_copy(name)
    if mod is None:
        _NOTICES[name] = (f"{what} is not built ({first}); the Python code ran instead "
                          "(the same results, slower; pip install . with gcc and the Python headers builds it)")
    return mod


def note_unusable(name: str, text: str) -> None:
    """An extension that loaded but cannot be used (a stale build): a notice too."""
    _NOTICES[name] = text


def notices() -> list[str]:
    """One line per extension that a core asked for and could not load."""
    return list(_NOTICES.values())


def _from_installed_copy(name: str) -> ModuleType | None:
    # every distribution named insfil on the path: a checkout's own insfil.egg-info (left by
    # pip in the source tree, first on the path when run from there) lists no built file
    files = [f for d in importlib.metadata.distributions(name="insfil") for f in (d.files or ())]
    stem = name.replace(".", "/")
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    for f in files:
        s = str(f)
        if s.startswith(stem + ".") and s.endswith(suffixes):
            path = f.locate()
            if not os.path.exists(path):
                continue
            spec = importlib.util.spec_from_file_location(name, path)
            if spec is None or spec.loader is None:
                continue
            try:
                mod = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(mod)
            except ImportError:
                continue
            return mod
    return None
