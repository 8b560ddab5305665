"""The runtime: the daemon and what it runs every cycle and at start (docs/control.md)."""
