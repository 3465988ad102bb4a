"""The compiled parts of insfil (everything else is in pyproject.toml).

The MCS-51 core's fast loop (emulator/hw/mcs51/_fast.c) is built with the machine's C
compiler by `pip install .`. It is optional: where it cannot be built (no compiler, no
Python headers) the install goes on and the pure-Python core runs, with a one-line notice.
INSFIL_PURE=1 selects the pure-Python core where the extension is built.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "emulator.hw.mcs51._fast",
            ["emulator/hw/mcs51/_fast.c"],
            extra_compile_args=["-O2"],
            optional=True,
        )
    ]
)
