"""Shared by the tests that run AVR images under simavr (firmware/sim): the tool check
(skip on a desk without the AVR tools, fail under CI=true) and a line-serial client."""

import time

import pytest
import serial

from firmware.sim.client import INSTALL_HINT, build_harness, env_ci, tools_missing


def require_avr_tools():
    """Skips (desk) or fails (CI=true) when gcc-avr, avr-libc or libsimavr-dev are missing;
    returns the harness binary, built."""
    missing = tools_missing()
    if missing:
        message = f'missing {", ".join(missing)}: {INSTALL_HINT}'
        if env_ci():
            pytest.fail(message)
        pytest.skip(message)
    return build_harness()


class LineSerial:
    """The test firmware's line protocol over the harness's pty (9600 baud like the bridge)."""

    def __init__(self, port: str):
        self.ser = serial.Serial(port, 9600, timeout=0.1)

    def readline(self, timeout: float = 10.0) -> str:
        end = time.monotonic() + timeout
        buf = b''
        while time.monotonic() < end:
            buf += self.ser.read_until(b'\n')
            if buf.endswith(b'\n'):
                return buf[:-1].decode(errors='replace')
        raise TimeoutError(f'no line from the firmware (got {buf!r})')

    def ask(self, line: str, timeout: float = 10.0) -> str:
        self.ser.write(line.encode() + b'\n')
        return self.readline(timeout)

    def close(self):
        self.ser.close()
