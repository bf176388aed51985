"""Errors of the bus that callers without Zenoh loaded (the CLI's top level) must be able to catch."""
from __future__ import annotations


class BusStartError(RuntimeError):
    """A session could not be opened; the message is one line naming the endpoint and the cause."""
