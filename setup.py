"""The compiled parts of insfil (everything else is in pyproject.toml).

The MCS-51 core's fast loop (emulator/hw/mcs51/_fast.c) and the ARM7 core's cycle hooks
(emulator/hw/arm7/_hooks.c) are built with the machine's C compiler by `pip install .`.
Both are optional: where they cannot be built (no compiler, no Python headers) the install
goes on and the pure-Python code runs (`insfil run` says so in one line). A source checkout
finds the installed copy's build (emulator/hw/native.py).
INSFIL_PURE=1 selects the pure-Python code where the extensions are built.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "emulator.hw.mcs51._fast",
            ["emulator/hw/mcs51/_fast.c"],
            extra_compile_args=["-O2"],
            optional=True,
        ),
        Extension(
            "emulator.hw.arm7._hooks",
            ["emulator/hw/arm7/_hooks.c"],
            extra_compile_args=["-O2"],
            optional=True,
        ),
    ]
)
