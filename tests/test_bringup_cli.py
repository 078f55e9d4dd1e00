"""The bring-up commands' argument errors: one line and exit status 2, before any work."""

from __future__ import annotations

import pytest

from softcath import PAPER_PROTOTYPE
from softcath.cli import main
from softcath.errors import InputError
from softcath.hardware import open_backend


def test_doctor_refuses_a_wiring_fault_on_a_real_board(capsys):
    assert main(["doctor", "--backend", "serial:/dev/ttyACM0", "--fault", "leak"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--backend simavr" in err


def test_doctor_refuses_other_backends(capsys):
    assert main(["doctor", "--backend", "sim"]) == 2
    assert "simavr or serial:PORT" in capsys.readouterr().err


def test_firmware_flash_names_a_missing_port(capsys):
    pytest.importorskip("serial")
    from softcath.hardware.flash import avrdude_missing

    if avrdude_missing():
        pytest.skip(avrdude_missing())
    assert main(["firmware", "flash", "--port", "/dev/softcath-no-such-port"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_the_serial_spec_takes_only_the_offered_link_rates():
    with pytest.raises(InputError, match="500000"):
        open_backend("serial:/dev/ttyACM0@9600", PAPER_PROTOTYPE)
