"""Run by scripts/check-wheel.sh inside a core-only venv of the built wheel.

Each check runs the installed ``softcath`` as a user would and looks at its
exit status and its one-line message. Prints one line per check and a
closing "N passed, N failed" line; exits 1 if any failed.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent
results: list[tuple[str, bool, str]] = []


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "softcath"), *args], capture_output=True, text=True,
                          timeout=timeout)


def check(name: str, ok: bool, detail: str = "") -> None:
    results.append((name, ok, detail))
    print(f"{'ok  ' if ok else 'FAIL'} {name}" + ("" if ok else f": {detail}"), flush=True)


def refuses_naming(name: str, extra: str, *args: str) -> None:
    proc = run(*args)
    err = proc.stderr.strip()
    check(name, proc.returncode == 2 and f"softcath[{extra}]" in err
          and err.count("\n") == 0 and "Traceback" not in err,
          f"exit {proc.returncode}, stderr {err[-300:]!r}")


def python_refuses(name: str, extra: str, code: str) -> None:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
    check(name, proc.returncode != 0 and f"softcath[{extra}]" in last
          and "Error" in last, last)


def main() -> int:
    import softcath

    here = Path(softcath.__file__).resolve()
    check("softcath is the installed package, not a checkout", "site-packages" in str(here),
          str(here))
    proc = run("fk", "--pressure-kpa", "R=689.4", "--json")
    ok = proc.returncode == 0 and json.loads(proc.stdout).get("converged") is True
    check("fk works core-only", ok, proc.stderr[-300:])

    refuses_naming("fk --plot names the plot extra", "plot",
                   "fk", "--pressure-kpa", "R=689.4", "--plot", "pose.png")
    refuses_naming("teleop names the web extra", "web", "teleop")
    refuses_naming("reproduce names the plot extra", "plot", "reproduce", "--out", "report")
    refuses_naming("vision compare names the vision extra", "vision", "vision", "compare",
                   "--cameras", "c.json", "--left", "l.png", "--right", "r.png")
    refuses_naming("sweep to parquet names the sweep extra before work", "sweep",
                   "sweep", "--grid", "braid_angle_deg=25:45:50", "--out", "s.parquet")
    check("sweep wrote nothing", not Path("s.parquet").exists())
    python_refuses("import softcath.app names the web extra", "web", "import softcath.app")
    python_refuses("import softcath.vision names the vision extra", "vision",
                   "import softcath.vision")
    python_refuses("plotting.pyplot() names the plot extra", "plot",
                   "from softcath.plotting import pyplot; pyplot()")

    packaged = here.parent / "_firmware"
    check("the wheel ships the firmware and harness sources",
          (packaged / "firmware" / "Makefile").is_file()
          and (packaged / "firmware" / "src" / "fw_core.c").is_file()
          and (packaged / "harness" / "softcath_harness.c").is_file(), str(packaged))
    refuses_naming("hil step names the hardware extra (pyserial)", "hardware",
                   "hil", "step", "--to-kpa", "300")
    if shutil.which("avr-gcc") and Path("/usr/include/simavr/sim_avr.h").exists():
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "pyserial"],
                       check=True)
        proc = run("hil", "step", "--to-kpa", "300", "--duration-ms", "300", "--no-trace",
                   "--json", timeout=600)
        ok = proc.returncode == 0 and "building the firmware" in proc.stderr
        check("hil step builds the packaged firmware into the cache and runs", ok,
              proc.stderr[-500:])
    else:
        proc = run("hil", "step", "--to-kpa", "300")
        check("hil step without the AVR toolchain says what to install",
              proc.returncode == 1 and "gcc-avr" in proc.stderr, proc.stderr[-300:])

    failed = sum(1 for _, ok, _ in results if not ok)
    print(f"{len(results) - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
