"""``softcath doctor`` on the simulated board: it passes on healthy wiring and names each fault."""

from __future__ import annotations

import pytest

from softcath import PAPER_PROTOTYPE
from softcath.hardware.firmware import toolchain_missing

pytestmark = [pytest.mark.simavr,
              pytest.mark.skipif(toolchain_missing() is not None,
                                 reason=str(toolchain_missing()))]


def _doctor(fault=None):
    from softcath.hardware.doctor import inject_wiring_fault, run_doctor
    from softcath.hardware.simavr import SimavrBackend

    with SimavrBackend(PAPER_PROTOTYPE) as backend:
        injected = inject_wiring_fault(backend.plant, fault) if fault else None
        return run_doctor(backend, injected=injected)


def _by_name(report):
    return {c.name: c for c in report.checks}


def test_the_healthy_board_passes_every_check():
    report = _doctor()
    assert report.passed, [(c.name, c.figure, c.look_at) for c in report.failed()]
    checks = _by_name(report)
    assert len(checks) == 12
    assert checks["watchdog"].values["vent_within_ms"] <= 300.0
    for m in "RGB":
        assert abs(checks[f"transducer {m} at rest"].values["offset_kpa"]) <= 15.0
        assert checks[f"over-pressure trip {m}"].values["tripped"]


def test_swapped_fill_wires_are_named():
    failed = {c.name: c for c in _doctor("swap-fill").failed()}
    assert {"valves of R", "valves of G"} <= set(failed)
    assert not any(name.startswith("transducer") for name in failed)
    assert "swapped" in failed["valves of R"].look_at
    assert "fills G" in failed["valves of R"].look_at


def test_swapped_bleed_wires_are_named():
    failed = {c.name: c for c in _doctor("swap-bleed").failed()}
    assert {"valves of G", "valves of B"} <= set(failed)
    assert "bleed valve of G" in failed["valves of G"].look_at


def test_an_unplugged_transducer_is_named():
    report = _doctor("unplugged")
    failed = {c.name: c for c in report.failed()}
    assert "transducer G at rest" in failed
    assert "unplugged" in failed["transducer G at rest"].look_at
    assert "A1" in failed["transducer G at rest"].look_at
    # the firmware's sensor trip vents every muscle: nothing else is blamed
    assert set(failed) == {"transducer G at rest"}
    assert _by_name(report)["valves of R"].verdict == "skip"


def test_a_leaking_muscle_is_named():
    failed = {c.name: c for c in _doctor("leak").failed()}
    assert set(failed) == {"leak at 300 kPa"}
    assert failed["leak at 300 kPa"].look_at.startswith("B ")
    assert failed["leak at 300 kPa"].values["decay_kpa_s"]["B"] > 5.0
