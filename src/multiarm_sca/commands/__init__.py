"""Command groups of the ``multiarm-sca`` CLI; each module defines ``register(subparsers)``."""
