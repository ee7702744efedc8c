"""The package's build backend: setuptools, plus the C++ build requirements for a wheel.

A wheel (``pip install .``, ``pip wheel .``) builds the compiled extension from ``cpp/`` (see
``setup.py``) and so asks for CMake, Ninja, nanobind and the C++ libraries as wheels; an
editable install (``pip install -e .``, as ``make`` does) skips the extension (``make`` builds
it from ``cpp/`` into the environment) and asks for setuptools alone.
"""

from __future__ import annotations

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F403  (the PEP 517 hooks of setuptools)

#: what the compiled extension is built with (headers and CMake packages come as wheels)
NATIVE_REQUIRES = [
    "cmake>=3.18",
    "ninja>=1.10",
    "nanobind>=2.0",
    "cmeel-eigen>=3.4",
    "proxsuite>=0.6",
    "libcoal>=3.0",
]


def get_requires_for_build_wheel(config_settings=None):
    return _setuptools.get_requires_for_build_wheel(config_settings) + NATIVE_REQUIRES
