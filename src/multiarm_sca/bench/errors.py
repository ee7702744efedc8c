"""The error of the benchmark library (imported by both the peers' timings and the peers'
controllers, so that neither imports the other)."""

from __future__ import annotations


class PeerUnavailable(Exception):
    """A peer cannot run on this scene (the reason is its message)."""
