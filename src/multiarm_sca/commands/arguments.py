"""Argument types shared by the commands (parsed before any heavy import)."""

from __future__ import annotations

import argparse


def arm_pair(text: str) -> list[str | int]:
    """``--pair a,b``: two arm names or indices, checked against the scene later
    (:meth:`multiarm_sca.scene.Scene.arm_pair`)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise argparse.ArgumentTypeError(f"expected two arms 'a,b', got '{text}'")
    return [int(p) if p.isdigit() else p for p in parts]
