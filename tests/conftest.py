"""Shared by every test: SIGINT behaves as in a terminal.

A shell starts a background job (CI in the background, `make test &`) with SIGINT ignored, and
every process started from it inherits that, so the tests that stop processes with SIGINT would
see them ignore it. Python's own handler here is reset to the default in every child."""

from __future__ import annotations

import signal

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
