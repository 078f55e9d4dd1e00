"""Ship the firmware and the simavr harness sources inside the wheel.

An installed softcath builds them on first use of the simavr back-end
(``softcath.hardware.firmware``); the checkout keeps building them with
``make -C firmware``. Everything else is configured in pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
#: Sources copied to softcath/_firmware/, keeping their relative layout
#: (firmware/Makefile finds the harness as ../harness).
FIRMWARE_SOURCES = ["firmware/Makefile", "firmware/src", "firmware/test", "harness"]


class BuildPyWithFirmware(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the checkout's firmware/ directly
        dest = Path(self.build_lib) / "softcath" / "_firmware"
        for rel in FIRMWARE_SOURCES:
            src = ROOT / rel
            if src.is_dir():
                shutil.copytree(src, dest / rel, dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("build", "*.o", "*.so"))
            else:
                (dest / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dest / rel)


setup(cmdclass={"build_py": BuildPyWithFirmware})
