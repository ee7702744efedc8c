"""Adapters of Γ to other control libraries. Each submodule imports its library when it is
imported itself (nothing in the package imports them): :mod:`multiarm_sca.adapters.pink`
needs ``pip install 'multiarm-sca[pink]'``."""
