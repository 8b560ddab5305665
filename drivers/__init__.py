"""Hardware abstraction: one async interface per device kind, and the real drivers.

Each device kind has a base class in its own module (``tracker``, ``spindle``, ``rsi``) that does
the shared work; a backend overrides a few small hooks.  The runtime's :mod:`rtctl.runtime.devices` picks
the backend from the typed config, so the daemon never asks "is this a sim?".  Drivers never
import the runtime, and the runtime never imports ``rtctl.sim``: emulators are peers on the wire,
not in-process fakes (both checked by the import contracts in pyproject.toml).
"""
