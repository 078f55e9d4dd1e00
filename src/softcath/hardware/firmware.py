"""Where the built firmware, the simavr harness and the host-compiled firmware logic are.

In a checkout, ``make -C firmware`` (run by the top Makefile's ``build``
target) writes them into ``firmware/build/``. An installed softcath (a wheel)
carries the firmware and harness sources as package data (``_firmware/``) and
builds them on first use into ``firmware-<version>/`` in the user's cache
directory (:func:`softcath.fileio.cache_dir`), which needs the AVR
toolchain and simavr. ``SOFTCATH_FIRMWARE_DIR`` names an already built
directory instead and skips the build.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

from ..errors import BackendError

__all__ = ["firmware_dir", "build_dir", "artifact", "toolchain_missing", "ensure_built",
           "is_checkout", "ARTIFACTS", "DEBIAN_PACKAGES"]

#: name -> file inside the build directory
ARTIFACTS = {
    "elf": "softcath.elf",
    "hex": "softcath.hex",
    "test_elf": "softcath_test.elf",
    "harness": "softcath-harness",
    "fwcore": "libfwcore.so",
    "unit_tests": "test_fw",
}

#: What building the firmware and the harness needs on Debian (scripts/setup-system.sh).
DEBIAN_PACKAGES = "gcc-avr avr-libc binutils-avr libsimavr-dev libelf-dev pkg-config"

_CHECKOUT_FIRMWARE = Path(__file__).resolve().parents[3] / "firmware"
#: The copy of ``firmware/`` and ``harness/`` a wheel ships (setup.py puts it there).
_PACKAGED_FIRMWARE = Path(__file__).resolve().parents[1] / "_firmware" / "firmware"


def is_checkout() -> bool:
    """True when softcath runs from a source checkout (``firmware/Makefile`` beside ``src/``)."""
    return (_CHECKOUT_FIRMWARE / "Makefile").exists()


def firmware_dir() -> Path:
    """The ``firmware/`` source folder: the checkout's, or the copy an installed package ships."""
    return _CHECKOUT_FIRMWARE if is_checkout() else _PACKAGED_FIRMWARE


def build_dir() -> Path:
    """Where the built artifacts are (or will be)."""
    env = os.environ.get("SOFTCATH_FIRMWARE_DIR")
    if env:
        return Path(env)
    if is_checkout():
        return _CHECKOUT_FIRMWARE / "build"
    from .. import __version__
    from ..fileio import cache_dir

    return cache_dir() / f"firmware-{__version__}"


def _how_to_build() -> str:
    if os.environ.get("SOFTCATH_FIRMWARE_DIR"):
        return "SOFTCATH_FIRMWARE_DIR names a folder without it; build there or unset it"
    if is_checkout():
        return (f"build it with `make -C firmware` (needs {DEBIAN_PACKAGES}: "
                "scripts/setup-system.sh)")
    return (f"softcath builds it there on first use from its packaged sources; that needs "
            f"the Debian packages {DEBIAN_PACKAGES}")


def artifact(name: str) -> Path:
    """Path of one built artifact; :class:`BackendError` saying how to build it if absent."""
    path = build_dir() / ARTIFACTS[name]
    if not path.exists():
        raise BackendError(f"{path} is missing; {_how_to_build()}")
    return path


def toolchain_missing() -> str | None:
    """Why the AVR/simavr toolchain is unusable here, or ``None`` when it is present."""
    for tool in ("make", "avr-gcc", "gcc", "pkg-config"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (Debian: apt-get install {DEBIAN_PACKAGES})"
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        return f"libsimavr-dev is not installed (Debian: apt-get install {DEBIAN_PACKAGES})"
    return None


_BUILD_LOCK = threading.Lock()
_BUILT = False


def ensure_built() -> None:
    """Build the firmware and the harness once per process (a no-op when up to date).

    In a checkout this is ``make -C firmware``; installed, the packaged sources
    are built into the cache directory (:func:`build_dir`), with one line on
    stderr the first time. Raises :class:`BackendError` naming the missing
    tool, or with make's output when the build fails.
    """
    global _BUILT
    with _BUILD_LOCK:
        if _BUILT or os.environ.get("SOFTCATH_FIRMWARE_DIR"):
            return
        src = firmware_dir()
        if not (src / "Makefile").exists():
            raise BackendError(f"the firmware sources are missing ({src}); reinstall softcath")
        out = build_dir()
        if all((out / f).exists() for f in ARTIFACTS.values()) and not is_checkout():
            _BUILT = True  # a packaged source tree does not change under an installed version
            return
        why = toolchain_missing()
        if why is not None:
            raise BackendError(f"the simavr back-end needs the firmware built from "
                               f"{src}, and {why}")
        cmd = ["make", "-s", "-C", str(src)]
        if not is_checkout():
            sys.stderr.write(f"softcath: building the firmware and the simavr harness into "
                             f"{out} (first use only)\n")
            cmd.append(f"BUILD={out}")
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BackendError("building the firmware failed:\n" + proc.stdout + proc.stderr)
        _BUILT = True
