"""Build of the wheel: the Python package of ``src/`` and, beside it, the compiled extension
``multiarm_sca_native`` (the C++ of ``cpp/``: the Γ evaluator, the control step and the near
field), built with CMake from the build requirements of ``pyproject.toml`` (Eigen, proxsuite
and coal's C++ library come as wheels, so ``pip install .`` needs only a C++17 compiler).

Without a compiler, or if the C++ build fails, the package is built without the extension and
runs on numpy (it says so once, through the logger, at the first controller). Set
``MULTIARM_SCA_BUILD_NATIVE=0`` to skip the extension. Editable installs (``pip install -e``)
skip it too: ``make`` builds it into the environment from ``cpp/`` (``pip install ./cpp``).
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
ENV = "MULTIARM_SCA_BUILD_NATIVE"


class BuildNative(build_ext):
    """``build_ext`` that configures and builds ``cpp/`` with CMake for the extension."""

    def run(self) -> None:
        if os.environ.get(ENV, "1").strip().lower() in ("0", "false", "no", "off"):
            self.announce(f"{ENV}=0: the compiled extension is not built", level=2)
            return
        if self.inplace or getattr(self, "editable_mode", False):
            self.announce("editable install: the compiled extension is built by make", level=2)
            return
        # an extension left in build/ by an earlier build is not shipped if this one fails
        Path(self.get_ext_fullpath("multiarm_sca_native")).unlink(missing_ok=True)
        try:
            self._build()
        except (OSError, subprocess.CalledProcessError) as exc:
            print(
                f"warning: the compiled extension multiarm_sca_native did not build ({exc}); "
                "multiarm-sca is installed without it and runs on numpy",
                file=sys.stderr,
            )

    def _build(self) -> None:
        cmake = shutil.which("cmake")
        if cmake is None:
            raise OSError("cmake not found")
        cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
        if cxx is None and shutil.which("clang++") is None:
            raise OSError("no C++ compiler (c++, g++ or clang++; or set CXX)")
        build = Path(self.build_temp).resolve() / "native"
        build.mkdir(parents=True, exist_ok=True)
        gen = ["-G", "Ninja"] if shutil.which("ninja") else []
        subprocess.run(
            [
                cmake, "-S", str(ROOT / "cpp"), "-B", str(build), *gen,
                "-DCMAKE_BUILD_TYPE=Release",
                "-DMULTIARM_SCA_BUILD_PYTHON=ON",
                "-DMULTIARM_SCA_BUILD_TESTS=OFF",
                "-DMULTIARM_SCA_BUILD_EXAMPLES=OFF",
                # the installed RPATH ($ORIGIN/cmeel.prefix/lib: coal's library in the
                # environment the wheel is installed into) on the built file itself
                "-DCMAKE_BUILD_WITH_INSTALL_RPATH=ON",
                f"-DPython_EXECUTABLE={sys.executable}",
            ],
            check=True,
        )  # fmt: skip
        jobs = str(max(1, min(os.cpu_count() or 1, 4)))
        subprocess.run([cmake, "--build", str(build), "--parallel", jobs], check=True)
        suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
        built = glob.glob(str(build / f"multiarm_sca_native*{suffix}"))
        if not built:
            raise OSError(f"the build left no multiarm_sca_native{suffix} in {build}")
        target = Path(self.get_ext_fullpath("multiarm_sca_native"))
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built[0], target)


setup(
    # a placeholder: the extension's sources are built by CMake in BuildNative
    ext_modules=[Extension("multiarm_sca_native", sources=[], optional=True)],
    cmdclass={"build_ext": BuildNative},
)
